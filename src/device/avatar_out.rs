//! The avatar feed's outputs of one run, opened, fed and finished together: the VMC sender
//! ([`super::vmc`]), the JSON-lines stream ([`super::jsonl`]) and the BVH file ([`super::bvh`]),
//! each where its option asks for it. `egopose run` and `egopose replay` both use this, so the
//! three are wired the same way on the board and in a replay.
use std::path::Path;

use super::bvh::BvhSink;
use super::jsonl::JsonlSink;
use super::sink::SinkSet;
use super::vmc::VmcSink;

/// The avatar outputs a run asked for.
#[derive(Debug, Default)]
pub struct AvatarOutputs {
    vmc: Option<VmcSink>,
    jsonl: Option<JsonlSink>,
    bvh: Option<BvhSink>,
}

/// How they fared, for the run's closing lines.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct AvatarSummary {
    /// The VMC sender's closing line, when there was one.
    pub vmc: Option<String>,
    /// JSON-lines datagrams that failed to send.
    pub jsonl_failed_sends: u64,
}

impl AvatarOutputs {
    /// Opens what is asked for: VMC to `vmc` (`HOST:PORT`; `pace` sends each record at its own
    /// time, for a replay), JSON lines to `jsonl` (a file or `udp:HOST:PORT`), BVH to `bvh`
    /// with frames `frame_period_ns` apart. A bad target is an error naming it.
    pub fn open(
        vmc: Option<&str>,
        pace: bool,
        jsonl: Option<&str>,
        bvh: Option<&Path>,
        frame_period_ns: i64,
    ) -> anyhow::Result<AvatarOutputs> {
        Ok(AvatarOutputs {
            vmc: vmc.map(|a| VmcSink::new(a, pace)).transpose()?,
            jsonl: jsonl.map(JsonlSink::new).transpose()?,
            bvh: bvh.map(|p| BvhSink::new(p, frame_period_ns)).transpose()?,
        })
    }

    /// Adds each open output to `sinks`.
    pub fn add_to<'a>(&'a mut self, sinks: &mut SinkSet<'a>) {
        if let Some(v) = self.vmc.as_mut() {
            sinks.add("VMC", v);
        }
        if let Some(j) = self.jsonl.as_mut() {
            sinks.add("JSON lines", j);
        }
        if let Some(b) = self.bvh.as_mut() {
            sinks.add("BVH", b);
        }
    }

    /// Flushes the JSON-lines file and finishes the BVH file (its header); says how the
    /// senders fared.
    pub fn finish(self) -> Result<AvatarSummary, super::sink::SinkError> {
        let summary = AvatarSummary {
            vmc: self.vmc.as_ref().map(VmcSink::summary),
            jsonl_failed_sends: self.jsonl.as_ref().map_or(0, |j| j.failed_sends),
        };
        if let Some(j) = self.jsonl {
            j.finish()?;
        }
        if let Some(b) = self.bvh {
            b.finish()?;
        }
        Ok(summary)
    }
}
