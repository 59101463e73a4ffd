//! Developer tool: small pressure steps on one sPAM in lockstep, printing setpoint and measured.
use anyhow::Context as _;
use softarm_server::control::Source;
use softarm_server::lab::lockstep::LockstepRobot;
use softarm_server::servo::calibrate::CalibrationRig;
fn main() -> anyhow::Result<()> {
    let config = softarm_server::config::load(&[])?;
    let mut r = LockstepRobot::new(&config)?;
    r.set(10000.0, [1500.0, 1500.0, 1500.0], Source::Manual);
    r.wait_s(6.0);
    for target in [1700.0, 2000.0, 2500.0, 2200.0, 1600.0] {
        r.set(10000.0, [1500.0, 1500.0, target], Source::Manual);
        for _ in 0..6 {
            r.wait_s(0.1);
            let s = r.shared.state.load().context("no state yet")?;
            println!(
                "target {target} meas {:.0} valve {:?} true {:.0}",
                s.pressure_pa[3],
                s.valves[3],
                r.sim.lock().true_pressures()[3]
            );
        }
    }
    Ok(())
}
