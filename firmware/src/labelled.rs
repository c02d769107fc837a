//! The labelled-test state machine: at most one test (Lachman, pivot shift or a
//! single-DoF test) is active at a time; its kind and flexion angle label the
//! samples in between (status bit `TEST_ACTIVE`) and the `TestStarted` /
//! `TestEnded` events that bracket them.

use laxity_shared::protocol::NakReason;
use laxity_shared::units::TestKind;

/// Flexion angles (deg, positive in flexion) a test may be labelled with:
/// hyperextension to deep flexion. Anything else is refused as `InvalidValue`.
pub const FLEXION_DEG_RANGE: (f32, f32) = (-30.0, 180.0);

/// The active test, if any.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Labeller {
    active: Option<(TestKind, f32)>,
}

impl Labeller {
    /// No test active.
    pub const fn new() -> Self {
        Self { active: None }
    }

    /// The active test and its flexion angle (deg).
    pub fn active(&self) -> Option<(TestKind, f32)> {
        self.active
    }

    /// Start a test. Refused if another is active (`TestAlreadyActive`), if
    /// samples are not streaming (`WrongStreamState`: a label with no data), or
    /// if the flexion angle is not finite or outside [`FLEXION_DEG_RANGE`].
    pub fn start(
        &mut self,
        kind: TestKind,
        flexion_deg: f32,
        streaming: bool,
    ) -> Result<(), NakReason> {
        if self.active.is_some() {
            return Err(NakReason::TestAlreadyActive);
        }
        if !streaming {
            return Err(NakReason::WrongStreamState);
        }
        if !flexion_deg.is_finite()
            || flexion_deg < FLEXION_DEG_RANGE.0
            || flexion_deg > FLEXION_DEG_RANGE.1
        {
            return Err(NakReason::InvalidValue);
        }
        self.active = Some((kind, flexion_deg));
        Ok(())
    }

    /// Stop the active test; returns it, or `NoTestActive`.
    pub fn stop(&mut self) -> Result<(TestKind, f32), NakReason> {
        self.active.take().ok_or(NakReason::NoTestActive)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use laxity_shared::units::{Axis, Direction};

    #[test]
    fn one_test_at_a_time() {
        let mut l = Labeller::new();
        assert_eq!(l.stop(), Err(NakReason::NoTestActive));
        assert_eq!(
            l.start(TestKind::Lachman, 30.0, false),
            Err(NakReason::WrongStreamState)
        );
        assert_eq!(
            l.start(TestKind::Lachman, f32::NAN, true),
            Err(NakReason::InvalidValue)
        );
        assert_eq!(
            l.start(TestKind::Lachman, 181.0, true),
            Err(NakReason::InvalidValue)
        );
        assert_eq!(l.active(), None);
        assert_eq!(l.start(TestKind::Lachman, 30.0, true), Ok(()));
        assert_eq!(
            l.start(TestKind::PivotShift, 30.0, true),
            Err(NakReason::TestAlreadyActive)
        );
        assert_eq!(l.active(), Some((TestKind::Lachman, 30.0)));
        assert_eq!(l.stop(), Ok((TestKind::Lachman, 30.0)));
        assert_eq!(l.stop(), Err(NakReason::NoTestActive));
        let k = TestKind::SingleDof {
            axis: Axis::IE,
            direction: Direction::Negative,
        };
        assert_eq!(l.start(k, 0.0, true), Ok(()));
        assert_eq!(l.active(), Some((k, 0.0)));
    }
}
