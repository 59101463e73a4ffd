//! The one owner of the setpoints: every writer (the operator's manual commands, the backbone,
//! the servo, the e-stop, calibration, scripts and benches) goes through [`SetpointArbiter`], and
//! the control loop reads its latest value without a lock.
//!
//! The sPAM setpoints belong to one writer at a time. A servo run [`claim`](SetpointArbiter::claim)s
//! them and then writes only while its claim stands; a manual write, a release or an e-stop ends
//! the claim. All writes serialise on one mutex holding the claim's generation, so an operator's
//! command can never be overwritten by a servo frame that was already in flight. The backbone
//! stays the operator's even while the servo points the tip: changing it keeps the claim.

use softarm_hardware::seqlock::SeqLock;
use std::sync::{Mutex, MutexGuard, PoisonError};

/// Requested pressures, Pa (gauge).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Setpoints {
    pub backbone_pa: f64,
    pub spam_pa: [f64; 3],
}

impl Setpoints {
    pub fn as_array(&self) -> [f64; 4] {
        [self.backbone_pa, self.spam_pa[0], self.spam_pa[1], self.spam_pa[2]]
    }
}

/// Who is setting the sPAM pressures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Source {
    #[default]
    Manual,
    Servo,
}

/// A servo run's hold on the sPAM setpoints; it lapses at the next manual write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Claim(u64);

#[derive(Debug, Default)]
pub struct SetpointArbiter {
    /// The writers' mutex, holding the generation of the current claim.
    generation: Mutex<u64>,
    /// What the loop reads.
    cell: SeqLock<(Setpoints, Source)>,
}

impl SetpointArbiter {
    fn writers(&self) -> MutexGuard<'_, u64> {
        self.generation.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The setpoints in force and who set them. Never blocks: the control loop calls it.
    pub fn load(&self) -> (Setpoints, Source) {
        self.cell.load()
    }

    /// A manual write: ends any claim and applies `change`; answers the setpoints now in force.
    pub fn manual(&self, change: impl FnOnce(&mut Setpoints)) -> Setpoints {
        let mut generation = self.writers();
        *generation += 1;
        let (mut sp, _) = self.cell.load();
        change(&mut sp);
        self.cell.store((sp, Source::Manual));
        sp
    }

    /// Sets every setpoint by hand (start-up, scripts, benches).
    pub fn set(&self, setpoints: Setpoints) {
        self.manual(|sp| *sp = setpoints);
    }

    /// The backbone alone: any claim on the sPAMs stands.
    pub fn backbone(&self, backbone_pa: f64) -> Setpoints {
        let _writers = self.writers();
        let (mut sp, source) = self.cell.load();
        sp.backbone_pa = backbone_pa;
        self.cell.store((sp, source));
        sp
    }

    /// Ends any claim; the pressures hold where they are set. True if a claim was in force.
    pub fn release(&self) -> bool {
        let mut generation = self.writers();
        *generation += 1;
        let (sp, source) = self.cell.load();
        self.cell.store((sp, Source::Manual));
        source == Source::Servo
    }

    /// Takes the sPAM setpoints for a servo run (or a calibration), ending any earlier claim.
    pub fn claim(&self) -> Claim {
        let mut generation = self.writers();
        *generation += 1;
        Claim(*generation)
    }

    /// Writes the sPAM setpoints if `claim` still stands; false once it has lapsed.
    pub fn write_claimed(&self, claim: Claim, spam_pa: [f64; 3]) -> bool {
        let generation = self.writers();
        if *generation != claim.0 {
            return false;
        }
        let (mut sp, _) = self.cell.load();
        sp.spam_pa = spam_pa;
        self.cell.store((sp, Source::Servo));
        true
    }

    /// Whether `claim` still stands.
    pub fn holds(&self, claim: Claim) -> bool {
        *self.writers() == claim.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_manual_write_ends_a_claim_and_the_backbone_does_not() {
        let arbiter = SetpointArbiter::default();
        let claim = arbiter.claim();
        assert!(arbiter.write_claimed(claim, [1000.0, 0.0, 0.0]));
        assert_eq!(arbiter.load().1, Source::Servo);
        arbiter.backbone(9000.0);
        assert!(arbiter.holds(claim));
        assert_eq!(
            arbiter.load(),
            (
                Setpoints {
                    backbone_pa: 9000.0,
                    spam_pa: [1000.0, 0.0, 0.0]
                },
                Source::Servo
            )
        );
        arbiter.manual(|sp| sp.spam_pa[1] = 2000.0);
        assert!(!arbiter.holds(claim));
        assert!(
            !arbiter.write_claimed(claim, [5000.0; 3]),
            "a lapsed claim writes nothing"
        );
        assert_eq!(
            arbiter.load(),
            (
                Setpoints {
                    backbone_pa: 9000.0,
                    spam_pa: [1000.0, 2000.0, 0.0]
                },
                Source::Manual
            )
        );
    }

    #[test]
    fn release_holds_the_pressures_and_says_whether_it_ended_a_claim() {
        let arbiter = SetpointArbiter::default();
        assert!(!arbiter.release());
        let claim = arbiter.claim();
        arbiter.write_claimed(claim, [3000.0, 0.0, 0.0]);
        assert!(arbiter.release());
        assert_eq!(
            arbiter.load(),
            (
                Setpoints {
                    backbone_pa: 0.0,
                    spam_pa: [3000.0, 0.0, 0.0]
                },
                Source::Manual
            )
        );
        let newer = arbiter.claim();
        assert!(
            !arbiter.holds(claim) && arbiter.holds(newer),
            "a new claim ends the old one"
        );
    }
}
