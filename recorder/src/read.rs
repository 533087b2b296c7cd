//! Reading a recording back: its summary, its metadata records, its
//! messages, and what `armctl inspect` reports (I1, I2 recomputed from the
//! recorded errors, exactly as the daemon's metrics sum them).

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::record::{channel, record_name};

/// Reading a recording failed.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("read {}: {source}", path.display())]
    Io {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("{}: not a valid MCAP file: {source}", path.display())]
    NotMcap {
        path: std::path::PathBuf,
        source: mcap::McapError,
    },
    #[error("{}: no summary section (the recording was not finalised)", path.display())]
    NotFinalised { path: std::path::PathBuf },
    /// A record of the file could not be read.
    #[error("the recording: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("no `{0}` metadata record")]
    NoRecord(&'static str),
    /// A message of a JSON channel is not what its schema says.
    #[error("a {topic} message: {source}")]
    Decode {
        topic: String,
        source: serde_json::Error,
    },
}

/// A recording, read into memory.
pub struct Recording {
    bytes: Vec<u8>,
    summary: mcap::Summary,
}

/// One telemetry record, as recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tel {
    pub tick: u64,
    pub wake_ns: u64,
    /// Wake minus the tick's deadline, ns (lockstep: 0).
    pub wake_lateness_ns: i64,
    pub state_seq: u64,
    pub t: f64,
    pub e: [f64; 2],
    pub tau: [f64; 2],
    pub controller: String,
    pub safe_state: u32,
    pub flags: u32,
    pub deadline_misses: u64,
}

/// One joint state, as recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct State {
    pub seq: u64,
    pub stamp_ns: u64,
    pub t: f64,
    pub q: [f64; 2],
    pub qd: [f64; 2],
    pub qdd: [f64; 2],
    pub flags: u32,
    pub epoch: u32,
}

/// One setpoint, as recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sp {
    pub seq: u64,
    pub t: f64,
    pub q_d: [f64; 2],
    pub qd_d: [f64; 2],
    pub qdd_d: [f64; 2],
}

impl Recording {
    /// Reads `path`; fails if it is not a complete MCAP file with a summary.
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let bytes = std::fs::read(path).map_err(|source| ReadError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let summary = mcap::Summary::read(&bytes)
            .map_err(|source| ReadError::NotMcap {
                path: path.to_path_buf(),
                source,
            })?
            .ok_or_else(|| ReadError::NotFinalised {
                path: path.to_path_buf(),
            })?;
        Ok(Self { bytes, summary })
    }

    pub fn summary(&self) -> &mcap::Summary {
        &self.summary
    }

    /// The metadata record `name`, if any.
    pub fn metadata(&self, name: &str) -> Result<Option<BTreeMap<String, String>>, ReadError> {
        for ix in &self.summary.metadata_indexes {
            if ix.name == name {
                let m = mcap::read::metadata(&self.bytes, ix)?;
                return Ok(Some(m.metadata));
            }
        }
        Ok(None)
    }

    /// The `run` record (how to run it again).
    pub fn run(&self) -> Result<BTreeMap<String, String>, ReadError> {
        self.metadata(record_name::RUN)?
            .ok_or(ReadError::NoRecord(record_name::RUN))
    }

    /// Every message of `topic` in file order: (log time, bytes).
    pub fn raw(&self, topic: &str) -> Result<Vec<(u64, Vec<u8>)>, ReadError> {
        let mut v = Vec::new();
        for m in mcap::MessageStream::new(&self.bytes)? {
            let m = m?;
            if m.channel.topic == topic {
                v.push((m.log_time, m.data.into_owned()));
            }
        }
        Ok(v)
    }

    /// The messages of a JSON channel, decoded as `T`, in file order.
    pub fn json<T: for<'a> Deserialize<'a>>(&self, topic: &str) -> Result<Vec<T>, ReadError> {
        self.raw(topic)?
            .iter()
            .map(|(_, d)| decode(topic, d))
            .collect()
    }

    /// The telemetry, by tick.
    pub fn telemetry(&self) -> Result<Vec<Tel>, ReadError> {
        let mut v: Vec<Tel> = self.json(channel::TELEMETRY)?;
        v.sort_by_key(|t| t.tick);
        Ok(v)
    }
}

fn decode<T: for<'a> Deserialize<'a>>(topic: &str, d: &[u8]) -> Result<T, ReadError> {
    serde_json::from_slice(d).map_err(|source| ReadError::Decode {
        topic: topic.to_string(),
        source,
    })
}

/// A channel of the file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChannelInfo {
    pub topic: String,
    pub schema: String,
    pub encoding: String,
    pub messages: u64,
}

/// Missing sequence numbers of one topic.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Gaps {
    pub missing: u64,
    /// The first few ranges [from, to] of missing numbers.
    pub ranges: Vec<[u64; 2]>,
}

/// What `armctl inspect` prints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Inspection {
    pub channels: Vec<ChannelInfo>,
    /// Log time of the last message minus the first, s.
    pub duration_s: f64,
    /// Simulated time covered by the telemetry, s (first and last tick's t).
    pub t_first: f64,
    pub t_last: f64,
    pub ticks: u64,
    /// Per topic.
    pub gaps: BTreeMap<String, Gaps>,
    /// Swaps, safe-state entries and exits, takeovers, in order.
    pub events: Vec<Value>,
    /// Eqs 45-46 over the recorded errors, summed as the daemon sums them.
    pub i1: f64,
    pub i2: f64,
    pub max_abs_e1: f64,
    pub max_abs_e2: f64,
    /// The recorder's own record (received, gaps, lost, joined_late).
    pub recorder: BTreeMap<String, String>,
    /// The controller's summary, when the launcher started the recorder.
    pub controller_summary: Option<Value>,
}

/// Mean-square errors (eqs 45-46) and max |e| over `tel`, in this order:
/// the same sum, in the same order, as `control_core::Metrics`.
pub fn figures(tel: &[Tel]) -> ([f64; 2], [f64; 2]) {
    let mut sum = [0.0f64; 2];
    let mut max = [0.0f64; 2];
    for r in tel {
        for j in 0..2 {
            sum[j] += r.e[j] * r.e[j];
            max[j] = max[j].max(r.e[j].abs());
        }
    }
    let n = tel.len().max(1) as f64;
    ([sum[0] / n, sum[1] / n], max)
}

fn gaps_of(mut seqs: Vec<u64>) -> Gaps {
    seqs.sort_unstable();
    seqs.dedup();
    let mut g = Gaps::default();
    for w in seqs.windows(2) {
        if w[1] > w[0] + 1 {
            g.missing += w[1] - w[0] - 1;
            if g.ranges.len() < 10 {
                g.ranges.push([w[0] + 1, w[1] - 1]);
            }
        }
    }
    g
}

#[derive(Deserialize)]
struct SeqOnly {
    seq: u64,
}

pub fn inspect(rec: &Recording) -> Result<Inspection, ReadError> {
    let s = rec.summary();
    let counts = s
        .stats
        .as_ref()
        .map(|st| st.channel_message_counts.clone())
        .unwrap_or_default();
    let mut channels: Vec<ChannelInfo> = s
        .channels
        .values()
        .map(|c| ChannelInfo {
            topic: c.topic.clone(),
            schema: c
                .schema
                .as_ref()
                .map(|s| s.name.clone())
                .unwrap_or_default(),
            encoding: c.message_encoding.clone(),
            messages: counts.get(&c.id).copied().unwrap_or(0),
        })
        .collect();
    channels.sort_by(|a, b| a.topic.cmp(&b.topic));
    let duration_s = s.stats.as_ref().map_or(0.0, |st| {
        st.message_end_time.saturating_sub(st.message_start_time) as f64 / 1e9
    });
    let tel = rec.telemetry()?;
    let (i, max) = figures(&tel);
    let mut gaps = BTreeMap::new();
    for topic in [channel::JOINT_STATE, channel::SETPOINT, channel::TORQUE] {
        let v: Vec<SeqOnly> = rec.json(topic)?;
        gaps.insert(
            topic.to_string(),
            gaps_of(v.into_iter().map(|x| x.seq).collect()),
        );
    }
    gaps.insert(
        channel::TELEMETRY.to_string(),
        gaps_of(tel.iter().map(|t| t.tick).collect()),
    );
    // In the order they happened: by log time (a daemon event's is its
    // tick's wake, a plant event's its state's stamp), file order on a tie.
    let mut raw = rec.raw(channel::EVENTS)?;
    raw.sort_by_key(|(lt, _)| *lt);
    let events: Vec<Value> = raw
        .iter()
        .map(|(_, d)| decode(channel::EVENTS, d))
        .collect::<Result<_, _>>()?;
    let controller_summary = rec
        .metadata(record_name::CONTROLLER_SUMMARY)?
        .and_then(|m| m.get("json").and_then(|j| serde_json::from_str(j).ok()));
    Ok(Inspection {
        channels,
        duration_s,
        t_first: tel.first().map_or(0.0, |t| t.t),
        t_last: tel.last().map_or(0.0, |t| t.t),
        ticks: tel.len() as u64,
        gaps,
        events,
        i1: i[0],
        i2: i[1],
        max_abs_e1: max[0],
        max_abs_e2: max[1],
        recorder: rec.metadata(record_name::RECORDER)?.unwrap_or_default(),
        controller_summary,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tel(tick: u64, e: [f64; 2]) -> Tel {
        Tel {
            tick,
            wake_ns: 0,
            wake_lateness_ns: 0,
            state_seq: tick,
            t: tick as f64 * 1e-3,
            e,
            tau: [0.0; 2],
            controller: "pd".into(),
            safe_state: 0,
            flags: 0,
            deadline_misses: 0,
        }
    }

    #[test]
    fn figures_are_the_metrics_of_the_control_core_bit_for_bit() {
        use control_laws::control_core::Metrics;
        let mut m = Metrics::new(0);
        let mut v = Vec::new();
        for k in 0..1000u64 {
            let e = [
                (k as f64 * 0.37).sin() * 1e-2,
                (k as f64 * 0.11).cos() * 3e-3,
            ];
            m.record(k, &e.into(), &[0.0, 0.0].into());
            v.push(tel(k, e));
        }
        let (i, max) = figures(&v);
        assert_eq!(i.map(f64::to_bits), m.i().map(f64::to_bits));
        assert_eq!(max.map(f64::to_bits), m.max_abs_e().map(f64::to_bits));
    }

    #[test]
    fn gaps_are_the_missing_ranges() {
        let g = gaps_of(vec![1, 2, 5, 6, 9, 3]);
        assert_eq!(g.missing, 3);
        assert_eq!(g.ranges, vec![[4, 4], [7, 8]]);
    }
}
