//! Reading an `.rrd` back with Rerun's own decoder: which entities it holds,
//! with how many rows and which components. Tests use it to check what the
//! Rerun sink wrote; `rsvac info FILE.rrd` prints it.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::Context as _;
use rerun::external::re_log_encoding::DecoderApp;
use rerun::log::{Chunk, LogMsg};

/// One entity of one store.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct EntitySummary {
    /// Rows over all non-static chunks.
    pub rows: usize,
    /// Rows logged as static data.
    pub static_rows: usize,
    /// Rows (static or not) per `Archetype:component` name.
    pub components: BTreeMap<String, usize>,
}

/// What an `.rrd` holds.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RrdSummary {
    /// Recording ids of the data (non-blueprint) stores.
    pub recording_ids: Vec<String>,
    /// Entities of the data store, by path (`/world/agent`, …).
    pub entities: BTreeMap<String, EntitySummary>,
    /// Entities of the blueprint store.
    pub blueprint_entities: usize,
    /// Blueprint activation commands.
    pub blueprint_activations: usize,
}

impl RrdSummary {
    pub fn rows(&self, entity: &str) -> usize {
        self.entities.get(entity).map(|e| e.rows).unwrap_or(0)
    }
}

/// Decodes every message of `bytes` (an .rrd stream).
pub fn summarise_bytes(bytes: &[u8]) -> anyhow::Result<RrdSummary> {
    let mut s = RrdSummary::default();
    let mut blueprint = std::collections::BTreeSet::new();
    for msg in
        DecoderApp::decode_eager(std::io::BufReader::new(bytes)).context("not an .rrd stream")?
    {
        match msg.context("the .rrd stream does not decode")? {
            LogMsg::SetStoreInfo(info) => {
                let id = &info.info.store_id;
                if id.kind() == rerun::StoreKind::Recording {
                    let rid = id.recording_id().to_string();
                    if !s.recording_ids.contains(&rid) {
                        s.recording_ids.push(rid);
                    }
                }
            }
            LogMsg::ArrowMsg(store, am) => {
                let chunk =
                    Chunk::from_arrow_msg(&am).context("an Arrow message does not decode")?;
                let path = chunk.entity_path().to_string();
                if store.kind() == rerun::StoreKind::Blueprint {
                    blueprint.insert(path);
                    continue;
                }
                let e = s.entities.entry(path).or_default();
                if chunk.is_static() {
                    e.static_rows += chunk.num_rows();
                } else {
                    e.rows += chunk.num_rows();
                }
                for d in chunk.component_descriptors() {
                    *e.components
                        .entry(d.display_name().to_string())
                        .or_default() += chunk.num_rows();
                }
            }
            LogMsg::BlueprintActivationCommand(_) => s.blueprint_activations += 1,
        }
    }
    s.blueprint_entities = blueprint.len();
    Ok(s)
}

pub fn summarise(path: &Path) -> anyhow::Result<RrdSummary> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    summarise_bytes(&bytes).with_context(|| format!("{}", path.display()))
}
