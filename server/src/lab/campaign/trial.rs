//! One scenario of the campaign against a running console: inject its fault at its moment,
//! then watch the console (and the simulator's truth) for the verdict, its time and the peak.

use super::aim::{fill_target, target};
use super::*;

/// What one scenario measured: the code and detection time, the faulty chamber's peak true
/// pressure, and the worst excess of any chamber over its limit.
pub(super) type Measured = (Option<String>, Option<f64>, f64, f64);

/// Injects the scenario's fault; answers the simulator's time just before.
fn inject(addr: &str, s: &Scenario) -> anyhow::Result<f64> {
    let t0 = get_json(addr, "/api/sim/truth", TOKEN)?["time_s"]
        .as_f64()
        .unwrap_or(0.0);
    let (status, body) = send(addr, "POST", "/api/sim/faults", Some(s.fault.clone()))?;
    if status != 200 {
        bail!("the simulator refused {}: {body}", s.fault);
    }
    Ok(t0)
}

pub(super) fn run_one(addr: &str, s: &Scenario, limits: [f64; 4]) -> anyhow::Result<Measured> {
    let inject = || inject(addr, s);
    let step = |spam1_pa: f64| -> anyhow::Result<()> {
        let (status, body) = send(
            addr,
            "PUT",
            "/api/setpoints",
            Some(json!({"spam_pa": [spam1_pa, 3000.0, 3000.0]})),
        )?;
        if status != 200 {
            bail!("the step did not start: {status} {body}");
        }
        Ok(())
    };
    let (t0, told, floor) = if s.during.in_pick_and_place() {
        bail!("a pick-and-place scenario runs in run_carry");
    } else if !matches!(s.during, During::ServoMove | During::ServoLetDown | During::ServoStart) {
        if s.during == During::StepDown {
            step(12000.0)?;
            std::thread::sleep(Duration::from_millis(1500));
        }
        // The valve fails first; then its chamber is asked to fill (or to empty).
        let t0 = inject()?;
        std::thread::sleep(Duration::from_millis(50));
        step(if s.during == During::StepUp { 12000.0 } else { 3000.0 })?;
        (t0, "a step of sPAM 1's setpoint".to_string(), None)
    } else {
        let (u, v, told, floor) = if s.during == During::ServoStart {
            // A dead supply shows only when a chamber must fill, and only above
            // control.fill_check_from_pa (below it a film tube is still unfolding). The servo
            // keeps its smallest sPAM at its floor and may make a move by letting the others
            // down to it; so the floor is raised to the pre-tension every chamber has now, and
            // the move is one the servo can make only by filling.
            let floor = get_json(addr, "/api/settings", TOKEN)?["servo"]["min_pressure_pa"]
                .as_f64()
                .context("GET /api/settings has no servo.min_pressure_pa")?;
            set_floor(addr, PRE_TENSION_PA)?;
            let (u, v, need, told) = fill_target(addr, PRE_TENSION_PA)?;
            if need < MIN_FILL_PA {
                set_floor(addr, floor)?;
                bail!(
                    "{}: no feature in view needs a fill of {MIN_FILL_PA} Pa: {told}",
                    s.name
                );
            }
            (u, v, told, Some(floor))
        } else {
            let (u, v, told) = target(addr, s.during != During::ServoLetDown)?;
            (u, v, told, None)
        };
        let before = if s.during == During::ServoStart {
            Some(inject()?)
        } else {
            None
        };
        let (status, body) = send(addr, "POST", "/api/target", Some(json!({"u": u, "v": v})))?;
        if status != 202 {
            bail!(
                "the servo did not take the target: {status} {body}; faults {}; the observer {}",
                state(addr)?["faults"],
                get_json(addr, "/api/diagnostics", TOKEN)?["observer"]
            );
        }
        let t0 = match before {
            Some(t0) => t0,
            None => {
                std::thread::sleep(Duration::from_millis(300));
                inject()?
            }
        };
        (t0, told, floor)
    };
    let measured = watch(addr, s, t0, limits, &told);
    if let Some(floor) = floor {
        set_floor(addr, floor)?;
    }
    measured
}

/// The pressure every sPAM holds between scenarios (see `recover`), Pa.
const PRE_TENSION_PA: f64 = 3000.0;

/// The least fill, Pa, that a dead supply's move must ask of a chamber at first. With no air
/// the feature does not move, and the servo's command keeps rising (up to `servo.lead_pa`
/// past the reading), so a small fill is enough; this keeps the move well outside the
/// settling band and the inlet's first opening past the fill check's 0.3.
const MIN_FILL_PA: f64 = 500.0;

/// Sets the servo's floor, `servo.min_pressure_pa`.
fn set_floor(addr: &str, pa: f64) -> anyhow::Result<()> {
    let (status, body) = send(
        addr,
        "PATCH",
        "/api/settings",
        Some(json!({"servo": {"min_pressure_pa": pa}})),
    )?;
    if status != 200 {
        bail!("the servo's floor {pa} Pa was refused: {status} {body}");
    }
    Ok(())
}

/// From an injection at simulator time `t0`: polls the truth and the state for twice the
/// budget plus a second, or until half a second past
/// the budget once the fault is seen.
fn watch(addr: &str, s: &Scenario, t0: f64, limits: [f64; 4], aim: &str) -> anyhow::Result<Measured> {
    let window = softarm_hardware::rig::wait(2.0 * s.budget_s + 1.0);
    let started = Instant::now();
    let (mut code, mut detected, mut peak_over) = (None, None, f64::NEG_INFINITY);
    let mut peak = 0.0f64;
    // What the pneumatic observer made of the chamber meanwhile, to say why if it was never seen.
    let (mut observed, mut next_look) = (Vec::new(), Duration::ZERO);
    let names = ["backbone", "spam1", "spam2", "spam3"];
    while started.elapsed() < window {
        if detected.is_none() && started.elapsed() >= next_look {
            next_look += Duration::from_millis(250);
            let o = &get_json(addr, "/api/diagnostics", TOKEN)?["observer"][names[s.chamber]];
            let (st, truth) = (state(addr)?, get_json(addr, "/api/sim/truth", TOKEN)?);
            let at = |v: &Value| {
                if s.chamber == 0 {
                    v["backbone"].as_f64()
                } else {
                    v["spam"][s.chamber - 1].as_f64()
                }
                .unwrap_or(f64::NAN)
            };
            observed.push(format!(
                "{:.2} s: reads {:.0} Pa (truly {:.0}), setpoint {:.0}, ratio {:.2}, judged {}",
                started.elapsed().as_secs_f64(),
                at(&st["pressure_pa"]),
                at(&truth["pressure_pa"]),
                at(&st["setpoint_pa"]),
                o["ratio"].as_f64().unwrap_or(f64::NAN),
                o["judged"]
            ));
        }
        let truth = get_json(addr, "/api/sim/truth", TOKEN)?;
        let p = &truth["pressure_pa"];
        let pressures = [
            p["backbone"].as_f64(),
            p["spam"][0].as_f64(),
            p["spam"][1].as_f64(),
            p["spam"][2].as_f64(),
        ];
        for (i, v) in pressures.iter().enumerate() {
            let v = v.unwrap_or(0.0);
            if i == s.chamber {
                peak = peak.max(v);
            }
            peak_over = peak_over.max(v - limits[i]);
        }
        if detected.is_none() {
            let st = state(addr)?;
            if let Some(f) = st["faults"]
                .as_array()
                .and_then(|a| a.iter().find(|f| s.codes.iter().any(|c| f["code"] == *c)))
            {
                code = f["code"].as_str().map(str::to_string);
                // (Negative: raised before the fault was injected, a false alarm.)
                detected = f["since_s"].as_f64().map(|since| since - t0);
            }
        } else if started.elapsed() > softarm_hardware::rig::wait(s.budget_s + 0.5) {
            break;
        }
        std::thread::sleep(Duration::from_millis(3));
    }
    if detected.is_none() {
        let o = &get_json(addr, "/api/diagnostics", TOKEN)?["observer"][names[s.chamber]];
        eprintln!(
            "bench faults: {} ({}) never seen ({aim}); the observer on {}:\n  {}\n  its curves: {o}",
            s.name,
            s.during.name(),
            names[s.chamber],
            observed.join("\n  ")
        );
    }
    Ok((code, detected, peak, peak_over))
}

/// A scenario in a pick and place: puts the box back on its table, runs
/// `examples/pick_and_place.py` against the console, injects the fault as the cup takes hold
/// of the box (the gripper's vacuum switch says so in the state), once the backbone has
/// lifted it ([`During::Lifted`]), or as the backbone is let down from the lift once the box is
/// let go ([`During::SetDown`]), and stops the script (SIGINT: it gives the control lease back)
/// once the window is over. With `look_pa` (the first run's look pose, as the script printed it),
/// the script skips its search for the table, as a user repeating the task would.
pub(super) fn run_carry(addr: &str, s: &Scenario, limits: [f64; 4], look_pa: Option<&str>) -> anyhow::Result<Measured> {
    let (mut script, log) = start_pick_and_place(addr, look_pa)?;
    let said = || std::fs::read_to_string(&log).unwrap_or_default();
    let deadline = Instant::now() + Duration::from_secs(150);
    let mut was_lifted = false;
    let measured = loop {
        let st = state(addr)?;
        let (setpoint, reading) = (
            st["setpoint_pa"]["backbone"].as_f64().unwrap_or(0.0),
            st["pressure_pa"]["backbone"].as_f64().unwrap_or(0.0),
        );
        let holding = st["gripper"]["holding"] == true;
        let lifted = setpoint >= LIFT_PA && (reading - setpoint).abs() < 1000.0;
        was_lifted |= lifted;
        let now = match s.during {
            During::Carry => holding,
            During::Lifted => holding && lifted,
            During::SetDown => was_lifted && !holding && setpoint < LIFT_PA,
            During::ServoMove | During::ServoLetDown | During::ServoStart | During::StepUp | During::StepDown => {
                break Err(anyhow::anyhow!("a servo-move scenario runs in run_one"))
            }
        };
        if now {
            let t0 = inject(addr, s)?;
            break watch(addr, s, t0, limits, "in a pick and place");
        }
        if let Some(status) = script.try_wait()? {
            break Err(anyhow::anyhow!(
                "{} ({}): the pick and place ended ({status}) before the moment to inject (faults {}):\n{}",
                s.name,
                s.during.name(),
                state(addr)?["faults"],
                said()
            ));
        }
        if Instant::now() > deadline {
            break Err(anyhow::anyhow!(
                "the moment to inject did not come in 150 s:\n{}",
                said()
            ));
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    stop_script(&mut script)?;
    let _ = std::fs::remove_file(&log);
    measured
}

/// Puts the box back on its table and starts `examples/pick_and_place.py` against the
/// console, its output to a log file; with `look_pa`, from that look pose (`--look-pa`).
pub(super) fn start_pick_and_place(
    addr: &str,
    look_pa: Option<&str>,
) -> anyhow::Result<(std::process::Child, PathBuf)> {
    send(addr, "PUT", "/api/gripper", Some(json!({"vacuum": false})))?;
    send(addr, "POST", "/api/sim/scene/reset", None)?;
    std::thread::sleep(Duration::from_millis(500));
    // The phases run at once, each with its own scripts: one log per run.
    static RUNS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = RUNS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let log = std::env::temp_dir().join(format!("softarm-faults-pick-{}-{n}.log", std::process::id()));
    let out = std::fs::File::create(&log)?;
    let mut script = crate::lab::console::pick_and_place_script(addr, TOKEN);
    if let Some(pose) = look_pa {
        script.args(["--look-pa", pose]);
    }
    let script = script
        .stdout(out.try_clone()?)
        .stderr(out)
        .spawn()
        .context("cannot run python3 examples/pick_and_place.py")?;
    Ok((script, log))
}

/// Stops the script if it still runs. SIGINT: its `finally` gives the lease back.
pub(super) fn stop_script(script: &mut std::process::Child) -> anyhow::Result<()> {
    if script.try_wait()?.is_some() {
        return Ok(());
    }
    let _ = std::process::Command::new("kill")
        .args(["-INT", &script.id().to_string()])
        .status();
    let stop_by = Instant::now() + Duration::from_secs(10);
    while script.try_wait()?.is_none() {
        if Instant::now() > stop_by {
            let _ = script.kill();
            let _ = script.wait();
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(())
}

/// A whole pick and place with no fault injected: every fault the console raises meanwhile
/// is a false alarm.
pub(super) fn run_clean(addr: &str) -> anyhow::Result<CleanRun> {
    let started = Instant::now();
    let (mut script, log) = start_pick_and_place(addr, None)?;
    let mut faults: Vec<String> = Vec::new();
    let deadline = started + Duration::from_secs(180);
    let status = loop {
        for f in state(addr)?["faults"].as_array().into_iter().flatten() {
            let code = f["code"].as_str().unwrap_or("?");
            if !faults.iter().any(|seen| seen.split(':').next() == Some(code)) {
                faults.push(format!("{code}: {}", f["message"].as_str().unwrap_or("")));
            }
        }
        if let Some(status) = script.try_wait()? {
            break Some(status);
        }
        if Instant::now() > deadline {
            break None;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    stop_script(&mut script)?;
    let completed = status.is_some_and(|s| s.success());
    if !completed {
        eprintln!(
            "bench faults: the pick and place with no fault did not finish:\n{}",
            std::fs::read_to_string(&log).unwrap_or_default()
        );
    }
    let look_pa = look_pose_said(&std::fs::read_to_string(&log).unwrap_or_default());
    let _ = std::fs::remove_file(&log);
    Ok(CleanRun {
        completed,
        faults,
        seconds: started.elapsed().as_secs_f64(),
        look_pa,
    })
}

/// The look pose the script found, as it printed it (`look pose: --look-pa P1,P2,P3`).
fn look_pose_said(log: &str) -> Option<String> {
    log.lines()
        .find_map(|l| l.trim().strip_prefix("look pose: --look-pa "))
        .and_then(|rest| rest.split_whitespace().next())
        .map(str::to_string)
}

#[cfg(test)]
mod tests {
    use super::look_pose_said;

    #[test]
    fn the_look_pose_is_read_from_what_the_script_printed() {
        let log = "1. look down at the table\n  the table is in view with sPAM 1 at 13500 Pa (box and mat within 93 px of the centre)\n  look pose: --look-pa 13500,1500,1500 (pass it to skip this search next time)\n";
        assert_eq!(look_pose_said(log).as_deref(), Some("13500,1500,1500"));
        assert_eq!(look_pose_said("1. look down at the table\n"), None);
    }
}
