//! Load limits: soft limits (set by the host) below fixed hard caps
//! (`units::HARD_CAP_FORCE_N`, `units::HARD_CAP_MOMENT_NMM`, the thesis's
//! protocol limits: 200 N, 20 N·m).
//!
//! Every sample is checked on every axis. The status flags are set in **every**
//! sample whose load exceeds a limit; the `LimitExceeded` event is raised in the
//! very sample that first exceeds a level (soft, then hard) and again after the
//! load has come back under the soft limit, so a sustained breach does not flood
//! the link with one event per millisecond.

use laxity_shared::protocol::{Limits, NakReason, Status};
use laxity_shared::units::{hard_cap_load, Axis, DOF};

/// Exceedance level of one axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default)]
pub enum Level {
    /// Within the soft limit.
    #[default]
    Ok,
    /// Above the soft limit, within the hard cap.
    Soft,
    /// Above the hard cap.
    Hard,
}

/// One limit crossing to report as an event.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Breach {
    /// Axis of the load component.
    pub axis: Axis,
    /// Measured load (N or N·mm).
    pub value: f32,
    /// The limit it exceeded (N or N·mm).
    pub limit: f32,
    /// Whether the hard cap was exceeded.
    pub hard: bool,
}

/// The hard caps per axis (N, N·mm).
pub fn hard_caps() -> [f32; DOF] {
    Axis::ALL.map(hard_cap_load)
}

/// Validate soft limits requested by the host: every value finite and `≥ 0`
/// (else `InvalidValue`) and not above the hard cap of its axis (else
/// `AboveHardCap(axis)`, first offending axis in axis order).
pub fn validate_limits(l: &Limits) -> Result<(), NakReason> {
    for axis in Axis::ALL {
        let v = l.load_abs_max[axis.index()];
        if !v.is_finite() || v < 0.0 {
            return Err(NakReason::InvalidValue);
        }
        if v > hard_cap_load(axis) {
            return Err(NakReason::AboveHardCap(axis));
        }
    }
    Ok(())
}

/// Per-axis limit monitor.
#[derive(Debug, Clone)]
pub struct Monitor {
    soft: [f32; DOF],
    level: [Level; DOF],
}

impl Monitor {
    /// A monitor with the given soft limits (clamped to the hard caps).
    pub fn new(soft: &Limits) -> Self {
        let caps = hard_caps();
        let mut s = [0.0; DOF];
        for i in 0..DOF {
            let v = soft.load_abs_max[i];
            s[i] = if v.is_finite() && v >= 0.0 && v <= caps[i] {
                v
            } else {
                caps[i]
            };
        }
        Self {
            soft: s,
            level: [Level::Ok; DOF],
        }
    }

    /// The soft limits in force (N, N·mm).
    pub fn soft_limits(&self) -> Limits {
        Limits {
            load_abs_max: self.soft,
        }
    }

    /// Replace the soft limits (call [`validate_limits`] first).
    pub fn set_soft_limits(&mut self, l: &Limits) {
        *self = Self {
            level: self.level,
            ..Self::new(l)
        };
    }

    /// Check one calibrated load: set the status bits of this sample and call
    /// `report` for each axis that crossed into a higher level in this sample.
    pub fn check(
        &mut self,
        load: &[f32; DOF],
        status: &mut Status,
        mut report: impl FnMut(Breach),
    ) {
        let caps = hard_caps();
        for axis in Axis::ALL {
            let i = axis.index();
            let v = load[i];
            let a = if v.is_finite() {
                v.abs()
            } else {
                f32::INFINITY
            };
            let level = if a > caps[i] {
                Level::Hard
            } else if a > self.soft[i] {
                Level::Soft
            } else {
                Level::Ok
            };
            match level {
                Level::Hard => {
                    status.set(Status::HARD_LIMIT);
                    status.set(Status::SOFT_LIMIT);
                }
                Level::Soft => status.set(Status::SOFT_LIMIT),
                Level::Ok => {}
            }
            if level > self.level[i] {
                let hard = level == Level::Hard;
                report(Breach {
                    axis,
                    value: v,
                    limit: if hard { caps[i] } else { self.soft[i] },
                    hard,
                });
            }
            // Re-arm only below the soft limit; a hard → soft step keeps `Hard`
            // latched so that oscillation around the cap reports once.
            if level == Level::Ok || level > self.level[i] {
                self.level[i] = level;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits(v: [f32; 6]) -> Limits {
        Limits { load_abs_max: v }
    }

    #[test]
    fn validation() {
        assert_eq!(
            validate_limits(&limits([200.0, 200.0, 200.0, 20_000.0, 20_000.0, 20_000.0])),
            Ok(())
        );
        assert_eq!(
            validate_limits(&limits([100.0, 200.1, 10.0, 1.0, 1.0, 1.0])),
            Err(NakReason::AboveHardCap(Axis::PD))
        );
        assert_eq!(
            validate_limits(&limits([100.0, 100.0, 10.0, 1.0, 20_001.0, 1.0])),
            Err(NakReason::AboveHardCap(Axis::IE))
        );
        assert_eq!(
            validate_limits(&limits([f32::NAN, 100.0, 10.0, 1.0, 1.0, 1.0])),
            Err(NakReason::InvalidValue)
        );
        assert_eq!(
            validate_limits(&limits([1.0, 1.0, -1.0, 1.0, 1.0, 1.0])),
            Err(NakReason::InvalidValue)
        );
    }

    #[test]
    fn soft_then_hard_then_rearm() {
        let mut m = Monitor::new(&limits([50.0, 50.0, 50.0, 5_000.0, 5_000.0, 5_000.0]));
        let mut events = heapless::Vec::<Breach, 8>::new();
        let run = |m: &mut Monitor, load: [f32; 6], ev: &mut heapless::Vec<Breach, 8>| {
            let mut s = Status::default();
            m.check(&load, &mut s, |b| ev.push(b).unwrap());
            s
        };
        // Within limits: nothing.
        let s = run(&mut m, [49.0, 0.0, 0.0, 0.0, 0.0, 0.0], &mut events);
        assert_eq!(s, Status(0));
        assert!(events.is_empty());
        // −60 N on AP: soft, one event with the signed value.
        let s = run(&mut m, [-60.0, 0.0, 0.0, 0.0, 0.0, 0.0], &mut events);
        assert!(s.has(Status::SOFT_LIMIT) && !s.has(Status::HARD_LIMIT));
        assert_eq!(events.len(), 1);
        assert_eq!(
            events[0],
            Breach {
                axis: Axis::AP,
                value: -60.0,
                limit: 50.0,
                hard: false
            }
        );
        // Still soft: flag, no new event.
        let s = run(&mut m, [-61.0, 0.0, 0.0, 0.0, 0.0, 0.0], &mut events);
        assert!(s.has(Status::SOFT_LIMIT));
        assert_eq!(events.len(), 1);
        // 21 N·m on FE: hard on FE, AP still soft.
        let s = run(&mut m, [-61.0, 0.0, 0.0, 0.0, 0.0, 21_000.0], &mut events);
        assert!(s.has(Status::HARD_LIMIT) && s.has(Status::SOFT_LIMIT));
        assert_eq!(events.len(), 2);
        assert_eq!(
            events[1],
            Breach {
                axis: Axis::FE,
                value: 21_000.0,
                limit: 20_000.0,
                hard: true
            }
        );
        // Back to zero: re-armed; a new soft breach on AP reports again.
        assert_eq!(run(&mut m, [0.0; 6], &mut events), Status(0));
        run(&mut m, [0.0, 0.0, 0.0, 0.0, 0.0, 6_000.0], &mut events);
        assert_eq!(events.len(), 3);
        assert_eq!(events[2].axis, Axis::FE);
        assert!(!events[2].hard);
    }

    #[test]
    fn not_finite_load_counts_as_hard_breach() {
        let mut m = Monitor::new(&limits([200.0, 200.0, 200.0, 20_000.0, 20_000.0, 20_000.0]));
        let mut s = Status::default();
        let mut n = 0;
        m.check(&[0.0, f32::NAN, 0.0, 0.0, 0.0, 0.0], &mut s, |b| {
            assert_eq!(b.axis, Axis::PD);
            assert!(b.hard);
            n += 1;
        });
        assert!(s.has(Status::HARD_LIMIT));
        assert_eq!(n, 1);
    }
}
