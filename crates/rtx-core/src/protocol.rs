//! The intersection protocol of `ir-spec/README.md` ("The intersection protocol") for one
//! candidate primitive: what `potential_intersection` opens, and what a report keeps once
//! the any hit program has decided. The interpreter (one ray) and the JIT (each lane) both
//! drive this state, so the rule is written once.

/// What an any hit program decided for a candidate (`ignore_intersection`,
/// `terminate_ray`, or neither).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AnyHit {
    Accept,
    Ignore,
    Terminate,
}

/// One ray's state while a candidate primitive is tested.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidacy {
    tmin: f64,
    /// The closest distance accepted so far: a candidate must lie at or before it.
    pub tmax: f64,
    /// What `potential_intersection` opened and no report has consumed yet.
    pending: Option<f64>,
    /// The last accepted report: its distance and material slot.
    pub accepted: Option<(f64, u32)>,
    /// An accepted report's any hit program called `terminate_ray`.
    pub terminated: bool,
}

impl Candidacy {
    /// A candidate of a ray whose interval is [`tmin`, `tmax`] (`tmax` the closest hit so far).
    pub fn new(tmin: f64, tmax: f64) -> Candidacy {
        Candidacy {
            tmin,
            tmax,
            pending: None,
            accepted: None,
            terminated: false,
        }
    }

    /// `potential_intersection`: opens the candidate at `t` if it lies in [tmin, tmax] (a NaN
    /// lies nowhere); the answer is whether it did.
    pub fn potential(&mut self, t: f64) -> bool {
        let ok = t >= self.tmin && t <= self.tmax;
        self.pending = ok.then_some(t);
        ok
    }

    /// `report_intersection` consumes the open candidate's distance; `None` when nothing is
    /// open (the report answers false and no any hit program runs).
    pub fn take_pending(&mut self) -> Option<f64> {
        self.pending.take()
    }

    /// Keeps the report of the candidate at `t` with material `slot` unless its any hit
    /// program ignored it; returns whether it was kept. A kept hit is the closest so far.
    pub fn decide(&mut self, t: f64, slot: u32, decision: AnyHit) -> bool {
        if decision == AnyHit::Ignore {
            return false;
        }
        self.accepted = Some((t, slot));
        self.tmax = t;
        self.terminated |= decision == AnyHit::Terminate;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_interval_is_closed_and_nan_is_outside() {
        let mut c = Candidacy::new(1.0, 2.0);
        assert!(c.potential(1.0) && c.potential(2.0));
        assert!(!c.potential(0.5) && !c.potential(2.5) && !c.potential(f64::NAN));
        assert_eq!(
            c.take_pending(),
            None,
            "a refused candidate closes the open one"
        );
        assert!(c.potential(1.5));
        assert_eq!(c.take_pending(), Some(1.5));
        assert_eq!(c.take_pending(), None, "a report consumes it");
    }

    #[test]
    fn decisions_keep_shrink_and_terminate() {
        let mut c = Candidacy::new(0.0, 10.0);
        assert!(!c.decide(4.0, 1, AnyHit::Ignore));
        assert_eq!((c.accepted, c.tmax, c.terminated), (None, 10.0, false));
        assert!(c.decide(4.0, 1, AnyHit::Accept));
        assert_eq!(
            (c.accepted, c.tmax, c.terminated),
            (Some((4.0, 1)), 4.0, false)
        );
        assert!(!c.potential(5.0), "beyond the closest hit");
        assert!(c.decide(3.0, 2, AnyHit::Terminate));
        assert_eq!(
            (c.accepted, c.tmax, c.terminated),
            (Some((3.0, 2)), 3.0, true)
        );
        assert!(c.decide(2.0, 0, AnyHit::Accept));
        assert!(c.terminated, "termination stays");
    }
}
