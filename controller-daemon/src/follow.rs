//! One followed stream per input. iceoryx2 lets several publishers write one
//! topic (a second plant started by mistake, a rogue or broken peer); the
//! daemon follows the samples of one publisher (its `origin`) per input and
//! drops the others, with the rule the plant applies to torque commands: a new
//! publisher takes over only after the followed one has been silent for the
//! input's latch time, and only once it has proved itself with
//! [`PROVE_SAMPLES`] increasing samples in a row.
//!
//! Fixed-size and allocation-free: it runs on the control thread, in the drain.

/// Increasing samples in a row a new stream must send, once the followed one
/// has timed out, before it is followed.
pub const PROVE_SAMPLES: u32 = 3;

/// How long the followed joint-state stream must be silent before another may
/// take over: the stale-state watchdog's latch time, so a takeover never comes
/// before the controller has latched `stale_state`.
pub fn state_latch_ns(cfg: &scenario::ScenarioConfig) -> u64 {
    (cfg.safety.state_latch_ms * 1e6) as u64
}

/// The same for setpoints: the setpoint watchdog's latch time.
pub fn setpoint_latch_ns(cfg: &scenario::ScenarioConfig) -> u64 {
    (cfg.safety.setpoint_latch_ms * 1e6) as u64
}

/// What to do with a sample that passed the content checks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// From the followed stream (or the first stream seen): judge it as usual.
    Followed,
    /// From another publisher: drop it (`other_stream`).
    Other,
    /// Another publisher proved itself after the followed one timed out: it is
    /// followed from this sample on. `from` is the old origin (0: none).
    TakeOver { from: u128 },
}

#[derive(Debug, Clone, Copy)]
pub struct Follow {
    latch_ns: u64,
    /// The followed publisher and when (receive-side clock) we last accepted
    /// one of its samples.
    followed: Option<(u128, u64)>,
    /// Publishers proving themselves: (origin, epoch, last seq, samples in a
    /// row). Several slots, so that one interleaving garbage (a fuzzer, a
    /// rogue) cannot keep a restarted plant from ever proving itself.
    candidates: [Option<(u128, u32, u64, u32)>; CANDIDATES],
}

/// Publishers tracked at once while proving themselves.
const CANDIDATES: usize = 4;

impl Follow {
    pub fn new(latch_ns: u64) -> Self {
        Self {
            latch_ns,
            followed: None,
            candidates: [None; CANDIDATES],
        }
    }

    /// True if `origin` is the followed publisher, or none is followed yet.
    #[inline]
    pub fn is_followed(&self, origin: u128) -> bool {
        self.followed.is_none_or(|(o, _)| o == origin)
    }

    /// Judges a well-formed sample (`seq`, `epoch`) from `origin`, received at
    /// `now_ns` (our clock, never the sender's stamps).
    #[inline]
    pub fn judge(&mut self, origin: u128, seq: u64, epoch: u32, now_ns: u64) -> Verdict {
        let Some((followed, last_ns)) = self.followed else {
            return Verdict::Followed;
        };
        if followed == origin {
            return Verdict::Followed;
        }
        if now_ns.saturating_sub(last_ns) < self.latch_ns {
            // The followed stream is live: nothing else steers the law, and
            // nothing proves itself meanwhile.
            self.candidates = [None; CANDIDATES];
            return Verdict::Other;
        }
        let slot = match self
            .candidates
            .iter()
            .position(|c| c.is_some_and(|(o, ..)| o == origin))
        {
            Some(i) => i,
            // A new one takes a free slot, else the one with the least proof.
            None => self
                .candidates
                .iter()
                .enumerate()
                .min_by_key(|(_, c)| c.map_or(0, |(.., n)| n + 1))
                .map_or(0, |(i, _)| i),
        };
        let n = match self.candidates[slot] {
            Some((o, e, last, n)) if o == origin && e == epoch && seq > last => n + 1,
            _ => 1,
        };
        self.candidates[slot] = Some((origin, epoch, seq, n));
        if n >= PROVE_SAMPLES {
            Verdict::TakeOver { from: followed }
        } else {
            Verdict::Other
        }
    }

    /// A sample of `origin` was accepted at `now_ns`.
    #[inline]
    pub fn accepted(&mut self, origin: u128, now_ns: u64) {
        if self.followed.is_some_and(|(o, _)| o != origin) {
            self.candidates = [None; CANDIDATES];
        }
        self.followed = Some((origin, now_ns));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn the_first_stream_is_followed_and_another_is_refused_while_it_lives() {
        let mut f = Follow::new(3 * MS);
        assert_eq!(f.judge(1, 10, 7, 0), Verdict::Followed);
        f.accepted(1, 0);
        for i in 0..100 {
            assert_eq!(f.judge(2, 1_000_000 + i, 9, MS), Verdict::Other);
        }
        assert_eq!(f.judge(1, 11, 7, 2 * MS), Verdict::Followed);
    }

    #[test]
    fn a_new_stream_takes_over_only_after_the_latch_and_three_increasing_samples() {
        let mut f = Follow::new(3 * MS);
        f.accepted(1, 0);
        // not yet timed out: no proving
        assert_eq!(f.judge(2, 1, 9, 2 * MS), Verdict::Other);
        assert_eq!(f.judge(2, 2, 9, 2 * MS), Verdict::Other);
        assert_eq!(f.judge(2, 3, 9, 2 * MS + 1), Verdict::Other);
        // timed out: three increasing in a row
        assert_eq!(f.judge(2, 4, 9, 3 * MS), Verdict::Other);
        assert_eq!(f.judge(2, 5, 9, 3 * MS), Verdict::Other);
        // a repeat restarts the count
        assert_eq!(f.judge(2, 5, 9, 3 * MS), Verdict::Other);
        assert_eq!(f.judge(2, 6, 9, 3 * MS), Verdict::Other);
        assert_eq!(f.judge(2, 7, 9, 3 * MS), Verdict::TakeOver { from: 1 });
        f.accepted(2, 3 * MS);
        assert_eq!(f.judge(1, 100, 7, 4 * MS), Verdict::Other);
    }

    #[test]
    fn a_stream_interleaved_with_garbage_still_proves_itself_but_garbage_never_does() {
        let mut f = Follow::new(MS);
        f.accepted(1, 0);
        // a fuzzer (origin 9, random seq) between each sample of a new plant (2)
        let garbage = [7u64, 3, 99, 1, 50, 2];
        let mut verdicts = Vec::new();
        for (i, g) in garbage.iter().enumerate() {
            assert_eq!(f.judge(9, *g, i as u32, 10 * MS), Verdict::Other);
            verdicts.push(f.judge(2, 100 + i as u64, 5, 10 * MS));
        }
        assert_eq!(
            verdicts[..3],
            [
                Verdict::Other,
                Verdict::Other,
                Verdict::TakeOver { from: 1 }
            ]
        );
        // a publisher whose seq never increases never takes over
        let mut f = Follow::new(MS);
        f.accepted(1, 0);
        for _ in 0..50 {
            assert_eq!(f.judge(3, 5, 0, 10 * MS), Verdict::Other);
        }
    }
}
