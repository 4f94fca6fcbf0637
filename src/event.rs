//! The one enum of everything worth recording (docs/architecture.md, "Data flow"). The payloads are
//! the protobuf messages of `proto/rsvac/v1/rsvac.proto`, so the MCAP sink
//! encodes them as they are and the MCAP reader yields them back unchanged.

use std::sync::Arc;

use prost::Message as _;

use crate::pb;

#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    Header(pb::RunHeader),
    Host(pb::Host),
    Transition(pb::Transition),
    Episode(pb::Episode),
    Rollout(pb::RolloutBatch),
    Field(pb::DynamicsField),
    RewardField(pb::RewardField),
    Metrics(pb::Metrics),
    Eval(pb::Evaluation),
    /// Parameter hashes, and the weights as safetensors bytes when attached.
    Checkpoint(pb::Checkpoint, Option<Arc<Vec<u8>>>),
    /// The learner's state (src/state.rs) as safetensors bytes, attached.
    Snapshot(pb::Snapshot, Option<Arc<Vec<u8>>>),
    /// The run's end; a diverged run's last good weights (safetensors) ride
    /// with it, attached as `weights_attachment`.
    End(pb::RunEnd, Option<Arc<Vec<u8>>>),
    /// Tabular experiments (src/tabular).
    SoftQ(pb::SoftQ),
    Switch(pb::SwitchPoint),
    Iteration(pb::TabularIteration),
    Visits(pb::StateVisits),
    /// A result card's digests (src/card.rs): a card's last message.
    Card(pb::Card),
}

/// A recorded channel: its MCAP topic and protobuf message name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Channel {
    pub topic: &'static str,
    pub schema: &'static str,
    /// False only for `/rsvac/host`: comparisons skip it.
    pub deterministic: bool,
}

pub const HEADER: Channel = Channel {
    topic: "/rsvac/run",
    schema: "rsvac.v1.RunHeader",
    deterministic: true,
};
pub const HOST: Channel = Channel {
    topic: "/rsvac/host",
    schema: "rsvac.v1.Host",
    deterministic: false,
};
pub const TRANSITION: Channel = Channel {
    topic: "/rsvac/env/transition",
    schema: "rsvac.v1.Transition",
    deterministic: true,
};
pub const EPISODE: Channel = Channel {
    topic: "/rsvac/env/episode",
    schema: "rsvac.v1.Episode",
    deterministic: true,
};
pub const ROLLOUT: Channel = Channel {
    topic: "/rsvac/model/rollout",
    schema: "rsvac.v1.RolloutBatch",
    deterministic: true,
};
pub const FIELD: Channel = Channel {
    topic: "/rsvac/model/field",
    schema: "rsvac.v1.DynamicsField",
    deterministic: true,
};
pub const REWARD_FIELD: Channel = Channel {
    topic: "/rsvac/model/reward_field",
    schema: "rsvac.v1.RewardField",
    deterministic: true,
};
pub const METRICS: Channel = Channel {
    topic: "/rsvac/train/metrics",
    schema: "rsvac.v1.Metrics",
    deterministic: true,
};
pub const EVAL: Channel = Channel {
    topic: "/rsvac/eval",
    schema: "rsvac.v1.Evaluation",
    deterministic: true,
};
pub const CHECKPOINT: Channel = Channel {
    topic: "/rsvac/checkpoint",
    schema: "rsvac.v1.Checkpoint",
    deterministic: true,
};
/// Not deterministic in the comparisons' sense: a replay's snapshot holds
/// its place in the recording where the run's holds the environment.
pub const SNAPSHOT: Channel = Channel {
    topic: "/rsvac/snapshot",
    schema: "rsvac.v1.Snapshot",
    deterministic: false,
};
pub const END: Channel = Channel {
    topic: "/rsvac/run/end",
    schema: "rsvac.v1.RunEnd",
    deterministic: true,
};

pub const SOFT_Q: Channel = Channel {
    topic: "/rsvac/tabular/soft_q",
    schema: "rsvac.v1.SoftQ",
    deterministic: true,
};
pub const SWITCH: Channel = Channel {
    topic: "/rsvac/tabular/switch",
    schema: "rsvac.v1.SwitchPoint",
    deterministic: true,
};
pub const ITERATION: Channel = Channel {
    topic: "/rsvac/tabular/iteration",
    schema: "rsvac.v1.TabularIteration",
    deterministic: true,
};
pub const VISITS: Channel = Channel {
    topic: "/rsvac/tabular/visits",
    schema: "rsvac.v1.StateVisits",
    deterministic: true,
};

pub const CARD: Channel = Channel {
    topic: "/rsvac/card",
    schema: "rsvac.v1.Card",
    deterministic: true,
};

impl Channel {
    /// Whether replay and resume check this channel's messages against a
    /// recording's: every deterministic channel but the header (which names
    /// the binary that wrote it; its config and seed are what is re-run).
    /// A card's digests are of the checked messages, not among them.
    pub fn checked(self) -> bool {
        self.deterministic && self != HEADER && self != CARD
    }
}

/// Every channel rsvac knows. A recording registers a channel when its
/// first message is written, so it holds only the channels it uses.
pub const CHANNELS: [Channel; 17] = [
    HEADER,
    HOST,
    TRANSITION,
    EPISODE,
    ROLLOUT,
    FIELD,
    REWARD_FIELD,
    METRICS,
    EVAL,
    CHECKPOINT,
    SNAPSHOT,
    END,
    SOFT_Q,
    SWITCH,
    ITERATION,
    VISITS,
    CARD,
];

pub fn channel_by_topic(topic: &str) -> Option<Channel> {
    CHANNELS.iter().copied().find(|c| c.topic == topic)
}

impl Event {
    pub fn channel(&self) -> Channel {
        match self {
            Event::Header(_) => HEADER,
            Event::Host(_) => HOST,
            Event::Transition(_) => TRANSITION,
            Event::Episode(_) => EPISODE,
            Event::Rollout(_) => ROLLOUT,
            Event::Field(_) => FIELD,
            Event::RewardField(_) => REWARD_FIELD,
            Event::Metrics(_) => METRICS,
            Event::Eval(_) => EVAL,
            Event::Checkpoint(..) => CHECKPOINT,
            Event::Snapshot(..) => SNAPSHOT,
            Event::End(..) => END,
            Event::SoftQ(_) => SOFT_Q,
            Event::Switch(_) => SWITCH,
            Event::Iteration(_) => ITERATION,
            Event::Visits(_) => VISITS,
            Event::Card(_) => CARD,
        }
    }

    /// The environment step the event belongs to (0 for the header and host).
    pub fn step(&self) -> u64 {
        match self {
            Event::Header(_) | Event::Host(_) => 0,
            Event::Transition(m) => m.step,
            Event::Episode(m) => m.step,
            Event::Rollout(m) => m.step,
            Event::Field(m) => m.step,
            Event::RewardField(m) => m.step,
            Event::Metrics(m) => m.step,
            Event::Eval(m) => m.step,
            Event::Checkpoint(m, _) => m.step,
            Event::Snapshot(m, _) => m.step,
            Event::End(m, _) => m.steps,
            Event::SoftQ(m) => m.step,
            Event::Switch(m) => m.step,
            Event::Iteration(m) => m.step,
            Event::Visits(m) => m.step,
            Event::Card(m) => m.step,
        }
    }

    pub fn encode(&self) -> Vec<u8> {
        match self {
            Event::Header(m) => m.encode_to_vec(),
            Event::Host(m) => m.encode_to_vec(),
            Event::Transition(m) => m.encode_to_vec(),
            Event::Episode(m) => m.encode_to_vec(),
            Event::Rollout(m) => m.encode_to_vec(),
            Event::Field(m) => m.encode_to_vec(),
            Event::RewardField(m) => m.encode_to_vec(),
            Event::Metrics(m) => m.encode_to_vec(),
            Event::Eval(m) => m.encode_to_vec(),
            Event::Checkpoint(m, _) => m.encode_to_vec(),
            Event::Snapshot(m, _) => m.encode_to_vec(),
            Event::End(m, _) => m.encode_to_vec(),
            Event::SoftQ(m) => m.encode_to_vec(),
            Event::Switch(m) => m.encode_to_vec(),
            Event::Iteration(m) => m.encode_to_vec(),
            Event::Visits(m) => m.encode_to_vec(),
            Event::Card(m) => m.encode_to_vec(),
        }
    }

    /// Decodes a recorded message of `channel` (attachments are not restored).
    pub fn decode(channel: Channel, data: &[u8]) -> Result<Event, prost::DecodeError> {
        Ok(match channel.topic {
            t if t == HEADER.topic => Event::Header(pb::RunHeader::decode(data)?),
            t if t == HOST.topic => Event::Host(pb::Host::decode(data)?),
            t if t == TRANSITION.topic => Event::Transition(pb::Transition::decode(data)?),
            t if t == EPISODE.topic => Event::Episode(pb::Episode::decode(data)?),
            t if t == ROLLOUT.topic => Event::Rollout(pb::RolloutBatch::decode(data)?),
            t if t == FIELD.topic => Event::Field(pb::DynamicsField::decode(data)?),
            t if t == REWARD_FIELD.topic => Event::RewardField(pb::RewardField::decode(data)?),
            t if t == METRICS.topic => Event::Metrics(pb::Metrics::decode(data)?),
            t if t == EVAL.topic => Event::Eval(pb::Evaluation::decode(data)?),
            t if t == CHECKPOINT.topic => Event::Checkpoint(pb::Checkpoint::decode(data)?, None),
            t if t == SNAPSHOT.topic => Event::Snapshot(pb::Snapshot::decode(data)?, None),
            t if t == SOFT_Q.topic => Event::SoftQ(pb::SoftQ::decode(data)?),
            t if t == SWITCH.topic => Event::Switch(pb::SwitchPoint::decode(data)?),
            t if t == ITERATION.topic => Event::Iteration(pb::TabularIteration::decode(data)?),
            t if t == VISITS.topic => Event::Visits(pb::StateVisits::decode(data)?),
            t if t == CARD.topic => Event::Card(pb::Card::decode(data)?),
            _ => Event::End(pb::RunEnd::decode(data)?, None),
        })
    }
}

impl pb::Evaluation {
    /// "exits low 40%, medium 60%, …": the exit-region fractions of Fig. 5.
    pub fn exits(&self) -> String {
        if self.low + self.medium + self.high + self.wall + self.top == 0.0 {
            // A task without exit regions (the MuJoCo environments).
            return format!(
                "terminated {:.0}%, timeout {:.0}%, {:.0}% of steps in the risky region",
                100.0 * self.terminated,
                100.0 * self.timeout,
                100.0 * self.risky_fraction
            );
        }
        format!(
            "exits low {:.0}%, medium {:.0}%, high {:.0}%, wall {:.0}%, top {:.0}%, timeout {:.0}%",
            100.0 * self.low,
            100.0 * self.medium,
            100.0 * self.high,
            100.0 * self.wall,
            100.0 * self.top,
            100.0 * self.timeout
        )
    }
}
