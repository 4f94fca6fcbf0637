//! Comparing recorded messages field by field, through the protobuf
//! descriptors alone (used by `rsvac diff` and replay verification).

use prost_reflect::{DescriptorPool, DynamicMessage, ReflectMessage as _, Value};

use crate::recording::DESCRIPTOR_SET;

/// Where two encodings of one message type first differ.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldDifference {
    pub field: String,
    pub expected: String,
    pub actual: String,
}

fn pool() -> DescriptorPool {
    DescriptorPool::decode(DESCRIPTOR_SET).expect("the embedded descriptor set is valid")
}

/// The first differing field (depth first, in field-number order) of two
/// encodings of `schema` (e.g. `rsvac.v1.Metrics`).
pub fn first_difference(schema: &str, expected: &[u8], actual: &[u8]) -> FieldDifference {
    let fallback = || FieldDifference {
        field: "(bytes)".into(),
        expected: format!("{} bytes", expected.len()),
        actual: format!("{} bytes", actual.len()),
    };
    let pool = pool();
    let Some(desc) = pool.get_message_by_name(schema) else {
        return fallback();
    };
    let (Ok(a), Ok(b)) = (
        DynamicMessage::decode(desc.clone(), expected),
        DynamicMessage::decode(desc, actual),
    ) else {
        return fallback();
    };
    diff_messages(&a, &b, "").unwrap_or_else(fallback)
}

fn diff_messages(a: &DynamicMessage, b: &DynamicMessage, prefix: &str) -> Option<FieldDifference> {
    for f in a.descriptor().fields() {
        let (va, vb) = (a.get_field(&f), b.get_field(&f));
        let path = format!("{prefix}{}", f.name());
        if let Some(d) = diff_values(&va, &vb, &path) {
            return Some(d);
        }
    }
    None
}

fn diff_values(a: &Value, b: &Value, path: &str) -> Option<FieldDifference> {
    match (a, b) {
        (Value::Message(ma), Value::Message(mb)) => diff_messages(ma, mb, &format!("{path}.")),
        (Value::List(la), Value::List(lb)) => {
            for (i, (x, y)) in la.iter().zip(lb).enumerate() {
                if let Some(d) = diff_values(x, y, &format!("{path}[{i}]")) {
                    return Some(d);
                }
            }
            (la.len() != lb.len()).then(|| FieldDifference {
                field: format!("{path}.len"),
                expected: la.len().to_string(),
                actual: lb.len().to_string(),
            })
        }
        (Value::String(sa), Value::String(sb))
            if sa != sb && (sa.contains('\n') || sb.contains('\n')) =>
        {
            // Multi-line text (the config): name the first differing line.
            let (la, lb): (Vec<&str>, Vec<&str>) = (sa.lines().collect(), sb.lines().collect());
            let i = la
                .iter()
                .zip(&lb)
                .position(|(x, y)| x != y)
                .unwrap_or(la.len().min(lb.len()));
            Some(FieldDifference {
                field: format!("{path} line {}", i + 1),
                expected: format!("{:?}", la.get(i).copied().unwrap_or("(end)")),
                actual: format!("{:?}", lb.get(i).copied().unwrap_or("(end)")),
            })
        }
        _ if value_bits_equal(a, b) => None,
        _ => Some(FieldDifference {
            field: path.to_string(),
            expected: show(a),
            actual: show(b),
        }),
    }
}

fn value_bits_equal(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::F32(x), Value::F32(y)) => x.to_bits() == y.to_bits(),
        (Value::F64(x), Value::F64(y)) => x.to_bits() == y.to_bits(),
        _ => a == b,
    }
}

fn show(v: &Value) -> String {
    match v {
        Value::F32(x) => format!("{x:?}"),
        Value::F64(x) => format!("{x:?}"),
        Value::String(s) if s.len() > 80 => format!(
            "{:?}…",
            &s[..s.char_indices().nth(80).map_or(s.len(), |c| c.0)]
        ),
        Value::Bytes(b) => format!("{} bytes", b.len()),
        other => format!("{other:?}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pb;
    use prost::Message as _;

    #[test]
    fn names_the_first_differing_field() {
        let a = pb::Metrics {
            step: 3,
            critic_loss: 1.0,
            ..Default::default()
        };
        let b = pb::Metrics {
            step: 3,
            critic_loss: 1.5,
            ..Default::default()
        };
        let d = first_difference("rsvac.v1.Metrics", &a.encode_to_vec(), &b.encode_to_vec());
        assert_eq!(d.field, "critic_loss");
        assert_eq!((d.expected.as_str(), d.actual.as_str()), ("1.0", "1.5"));
        let a = pb::Transition {
            action: vec![1.0, 2.0],
            ..Default::default()
        };
        let b = pb::Transition {
            action: vec![1.0, 2.5],
            ..Default::default()
        };
        let d = first_difference(
            "rsvac.v1.Transition",
            &a.encode_to_vec(),
            &b.encode_to_vec(),
        );
        assert_eq!(d.field, "action[1]");
    }
}
