//! `softarm bench faults`: the fault campaign. A console (a child process, recording) servoes
//! the tip onto a target; mid-move, one fault is injected through `/api/sim/faults` (a stuck
//! closed inlet during a step of its chamber's setpoint instead: it shows only when the
//! chamber must fill). After the faults, that console runs a whole pick and place with no fault,
//! which must finish and raise nothing (what the observer learned while the faults came must
//! not make it cry wolf). Meanwhile, each kind again during a pick and place
//! (`examples/pick_and_place.py`, run as a user runs it) on a second console, the two phases at
//! once (each waits on its robot far more than it computes): on the backbone,
//! as the cup takes hold of the box and the backbone lifts it (the pneumatic observer's, once
//! it holds the box up). Both consoles run as the console ships. For each kind it measures,
//! against the contract's budget:
//!
//! - the detection time, from the injection to the fault in `/api/state`;
//! - the faulty chamber's peak true pressure (`/api/sim/truth`, polled every few
//!   milliseconds), and every chamber's against its limit plus its margin;
//! - whether the fault's event is in the `.rrd` (read back with `rerun rrd print`);
//! - with `--browser`, whether the console page (Chromium) showed the banner.
//!
//! Then it clears the fault, resets (and puts the box back on its table) and goes on with the
//! next kind.

use super::console::{get_json, send_json, start_console_recording};
use super::evidence::{recorded_events, BannerWatch};
use super::Report;
use anyhow::{bail, Context as _};
use scenarios::{carry_scenarios, scenarios, During, Scenario};
use serde::Serialize;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use trial::{run_carry, run_clean, run_one};

#[derive(Debug, clap::Args)]
pub struct FaultsBenchArgs {
    /// Also watch the console page in Chromium (tests/browser/banner.mjs) for each banner.
    #[arg(long)]
    pub browser: bool,
    #[arg(long)]
    pub json: bool,
    /// Run only the faults whose kind or phase contains this (e.g. "drift", "lifted"); a
    /// partial run skips the clean pick and place.
    #[arg(long)]
    pub only: Option<String>,
    /// The suite's campaign: every kind in a servo move, and in a pick and place only those the
    /// loaded backbone changes (the pneumatic observer's and the valves'). The faults told by
    /// the signal alone (sensor and camera), the same rule on every chamber, are left to the
    /// full run: each pick-and-place scenario costs a whole approach to the box (about 45 s).
    #[arg(long)]
    pub quick: bool,
    /// Run one phase only, on its own console: the servo moves (then the clean pick and place
    /// on that console), or the pick and place. The suite runs each as a test of its own.
    #[arg(long, value_enum)]
    pub phase: Option<PhaseName>,
    /// Start the consoles' observers from nothing, to learn the chambers in use (by default
    /// they start from curves identified first, as `softarm doctor --identify-observer` does).
    #[arg(long)]
    pub unidentified: bool,
    /// Instead of the scripted campaign: N scenarios drawn at random (kind, chamber, size,
    /// setpoints, moment), run in lockstep on the virtual clock (`lab/campaign/random.rs`).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=10_000))]
    pub random: Option<u32>,
    /// The random campaign's seed (default: drawn, and printed so that a run can be replayed).
    #[arg(long, requires = "random")]
    pub seed: Option<u64>,
}

/// The campaign's two phases, each on a console of its own.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PhaseName {
    /// Every kind injected mid-move, then a pick and place with no fault.
    Moves,
    /// The kinds injected during a pick and place.
    Pick,
}

/// A fault raised more than this before its injection was not its detection but a false alarm
/// (the simulator's and the loop's clocks are read a moment apart), s.
const EARLY_S: f64 = 0.05;

#[derive(Debug, Serialize)]
pub struct Outcome {
    pub kind: String,
    /// "servo move", "pressure step up" or "down", or "pick and place".
    pub during: &'static str,
    pub fault: Value,
    pub budget_s: f64,
    /// The first matching fault code, and how long after the injection it was raised.
    pub code: Option<String>,
    pub detection_s: Option<f64>,
    /// The highest true pressure of the faulty chamber from the injection to the end of the
    /// window, and its limit (its maximum plus the margin), Pa.
    pub peak_true_pa: f64,
    pub limit_pa: f64,
    /// How far any chamber's true pressure came to its own limit (negative: stayed below), Pa.
    pub worst_over_limit_pa: f64,
    pub in_recording: bool,
    /// None without `--browser`.
    pub banner: Option<bool>,
    /// What the scenario took on the wall clock, its recovery before it included, s.
    pub seconds: f64,
}

impl Outcome {
    pub fn passed(&self) -> bool {
        let safe = self.worst_over_limit_pa <= 0.0 && self.detection_s.is_none_or(|d| d >= -EARLY_S);
        let shown = self.detection_s.is_none() || (self.in_recording && self.banner != Some(false));
        safe && shown && self.detection_s.is_some_and(|d| d <= self.budget_s)
    }
}

/// A whole pick and place with no fault injected, on the console that has just been through
/// the servo-move faults: it must finish and raise nothing.
#[derive(Debug, Serialize)]
pub struct CleanRun {
    /// Whether the script put the box on the mat (exit 0).
    pub completed: bool,
    /// Each fault the console raised meanwhile (a false alarm), `code: message`.
    pub faults: Vec<String>,
    pub seconds: f64,
    /// The look pose the script found (`--look-pa`), for the runs after it.
    #[serde(skip)]
    pub look_pa: Option<String>,
}

impl CleanRun {
    pub fn passed(&self) -> bool {
        self.completed && self.faults.is_empty()
    }
}

#[derive(Debug, Serialize)]
pub struct FaultsReport {
    pub outcomes: Vec<Outcome>,
    /// None in a partial run (`--only`).
    pub clean_pick_and_place: Option<CleanRun>,
    pub all_passed: bool,
    /// The servo-move phase's, and the pick-and-place phase's.
    pub recordings: Vec<String>,
    /// Each phase's wall time, its console's start and its recording's check included, then
    /// the whole campaign's (the phases run at once), s.
    pub phase_seconds: Vec<(&'static str, f64)>,
    /// With `--quick`: the pick-and-place scenarios left to the full run.
    pub left_out: Vec<String>,
}

impl Report for FaultsReport {
    fn text(&self) -> String {
        let mut out = String::from("fault campaign on the simulator (peak: the faulty chamber's true pressure; limit: its maximum plus the margin)\n");
        out.push_str(&format!(
            "  {:<32} {:<24} {:>8} {:>10} {:>15} {:>6} {:>7}  code\n",
            "fault", "during", "budget", "detected", "peak/limit kPa", "rrd", "banner"
        ));
        for o in &self.outcomes {
            out.push_str(&format!(
                "  {:<32} {:<24} {:>7.2}s {:>10} {:>7.1}/{:<7.1} {:>6} {:>7}  {}{}\n",
                o.kind,
                o.during,
                o.budget_s,
                o.detection_s.map_or("never".into(), |d| format!("{d:.3} s")),
                o.peak_true_pa / 1e3,
                o.limit_pa / 1e3,
                if o.in_recording { "yes" } else { "NO" },
                o.banner.map_or("-", |b| if b { "yes" } else { "NO" }),
                o.code.as_deref().unwrap_or("-"),
                if o.passed() { "" } else { "  FAILED" },
            ));
        }
        if let Some(clean) = &self.clean_pick_and_place {
            out.push_str(&format!(
                "  then a pick and place with no fault, on the servo-move console: {} in {:.0} s, {}{}\n",
                if clean.completed { "done" } else { "NOT done" },
                clean.seconds,
                if clean.faults.is_empty() {
                    "no fault raised".to_string()
                } else {
                    format!("raised {}", clean.faults.join("; "))
                },
                if clean.passed() { "" } else { "  FAILED" },
            ));
        }
        let phases: Vec<String> = self
            .phase_seconds
            .iter()
            .map(|(p, s)| format!("{p} {s:.0} s"))
            .collect();
        out.push_str(&format!(
            "  recordings: {}\n  took: {}",
            self.recordings.join(", "),
            phases.join(", ")
        ));
        if !self.left_out.is_empty() {
            out.push_str(&format!(
                "\n  left to the full run (--quick): {}",
                self.left_out.join(", ")
            ));
        }
        out
    }
}

const TOKEN: &str = "bench-faults-012";
/// How long the page may take to show a raised fault's banner: far more than a page on an idle
/// machine needs (tens of ms), so that only a banner that never shows is a miss.
const BANNER_WITHIN: Duration = Duration::from_secs(5);
/// A backbone setpoint this high is the pick and place's lift (`examples/pick_and_place.py`
/// lifts at 26 kPa, and works at 10).
const LIFT_PA: f64 = 20000.0;

mod aim;
pub mod random;
mod scenarios;
mod trial;

fn send(addr: &str, method: &str, path: &str, body: Option<Value>) -> anyhow::Result<(u16, Value)> {
    send_json(addr, method, path, TOKEN, body.as_ref())
}

fn state(addr: &str) -> anyhow::Result<Value> {
    get_json(addr, "/api/state", TOKEN)
}

/// Clears the target, the faults and the latch, and puts the arm back at rest.
pub(crate) fn recover(addr: &str, token: &str) -> anyhow::Result<()> {
    let send = |method: &str, path: &str, body: Option<Value>| send_json(addr, method, path, token, body.as_ref());
    let faults = || -> anyhow::Result<Value> { Ok(get_json(addr, "/api/state", token)?["faults"].clone()) };
    send("DELETE", "/api/target", None)?;
    send("DELETE", "/api/sim/faults", None)?;
    // A sensor that comes back from a fault jumps to the truth (a rate fault of its own): let
    // that happen before the reset, and reset until the state is clean.
    std::thread::sleep(Duration::from_millis(300));
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let (status, body) = send("POST", "/api/reset", None)?;
        std::thread::sleep(Duration::from_millis(200));
        if status == 200 && faults()?.as_array().is_some_and(Vec::is_empty) {
            break;
        }
        if Instant::now() > deadline {
            bail!("the console does not reset: {body}; faults {}", faults()?);
        }
    }
    // sPAMs pre-tensioned at 3 kPa: below about 2 kPa a film tube is still unfolding, and a
    // chamber that cannot fill there cannot be told from one that fills slowly.
    send(
        "PUT",
        "/api/setpoints",
        Some(json!({"backbone_pa": 10000.0, "spam_pa": [3000.0, 3000.0, 3000.0]})),
    )?;
    std::thread::sleep(Duration::from_millis(2000));
    Ok(())
}

/// Waits for the console's start-up calibration: the servo needs it.
pub(crate) fn wait_calibrated(addr: &str, token: &str) -> anyhow::Result<()> {
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        if let Ok(s) = get_json(addr, "/api/state", token) {
            if s["servo"]["jacobian_px_per_pa"].is_array() && s["servo"]["calibrating"] != true {
                return Ok(());
            }
        }
        if Instant::now() > deadline {
            bail!("the console did not calibrate its servo");
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// Fills and vents sPAM 1 and the backbone until the pneumatic observer knows each over the
/// pressures the campaign uses: the console learns each chamber's curves from its own fills
/// and vents, as an operator's first moves would give it.
fn exercise_until_observed(addr: &str) -> anyhow::Result<()> {
    let learned = || -> anyhow::Result<bool> {
        let o = get_json(addr, "/api/diagnostics", TOKEN)?["observer"].clone();
        // The highest and the lowest pressure each curve knows.
        let spans = |c: &str, curve: &str| -> Option<(f64, f64)> {
            let points = o[c][curve].as_array()?;
            let ps = points.iter().filter_map(|p| p[0].as_f64());
            ps.clone().reduce(f64::min).zip(ps.reduce(f64::max))
        };
        let covers = |c: &str, curve: &str, lo: f64, hi: f64| spans(c, curve).is_some_and(|(a, b)| a <= lo && b >= hi);
        // sPAM 1 from where the servo holds it (its 1.5 kPa floor) to the steps'; the backbone filling at its 10 kPa
        // (a leak) and venting from there: up to the bin below it, as it may be judged one bin
        // beyond what it knows (by the bins' centres).
        Ok(covers("spam1", "fill", 1600.0, 11000.0)
            && covers("spam1", "vent", 1900.0, 11000.0)
            && covers("backbone", "fill", 9000.0, 9000.0)
            && covers("backbone", "vent", 9000.0, 9000.0))
    };
    for _ in 0..8 {
        if learned()? {
            return Ok(());
        }
        for (backbone_pa, spam1_pa) in [
            (10000.0, 14000.0),
            (6000.0, 1000.0),
            (10000.0, 12000.0),
            (8000.0, 3000.0),
            (10000.0, 8000.0),
            (10000.0, 3000.0),
        ] {
            send(
                addr,
                "PUT",
                "/api/setpoints",
                Some(json!({"backbone_pa": backbone_pa, "spam_pa": [spam1_pa, 3000.0, 3000.0]})),
            )?;
            std::thread::sleep(Duration::from_millis(1500));
        }
    }
    if learned()? {
        return Ok(());
    }
    bail!(
        "the pneumatic observer did not learn the chambers: {}",
        get_json(addr, "/api/diagnostics", TOKEN)?["observer"]
    )
}

/// What a phase gives: its outcomes, the clean pick and place it ran last (if asked to), and its
/// recording.
type Phase = (Vec<Outcome>, Option<CleanRun>, PathBuf);

/// A phase run on its own thread: its name, what it gave, and its wall time in seconds.
type TimedPhase = anyhow::Result<(&'static str, Phase, f64)>;

/// One console, recording into `dir`, through `scenarios`: the outcomes, each checked against
/// the recording the console leaves when it stops.
fn run_phase(
    files: &[PathBuf],
    dir: &Path,
    scenarios: Vec<Scenario>,
    args: &FaultsBenchArgs,
    limits: [f64; 4],
    then_clean: bool,
    bars: &indicatif::MultiProgress,
) -> anyhow::Result<Phase> {
    std::fs::create_dir_all(dir)?;
    let console = start_console_recording(files, TOKEN, Some(dir))?;
    let addr = console.addr.clone();
    // A failure says what the console said before it (a target refused or lost, a fault).
    let scenarios_run = || -> anyhow::Result<_> {
        wait_calibrated(&addr, TOKEN)?;
        let scenarios_moved = scenarios.iter().any(|s| !s.during.in_pick_and_place());
        // The pick-and-place scenarios start from the look pose the first run found: each
        // would search the table again for about 20 s, the same pose every time.
        let mut look_pa = None;
        if scenarios_moved {
            exercise_until_observed(&addr)?;
        } else {
            // The session's first pick and place, with no fault: the pneumatic observer learns the
            // backbone's lift and set-down from it, as from an operator's first run. It must raise
            // nothing.
            let first = run_clean(&addr)?;
            if !first.passed() {
                bail!(
                    "the first pick and place, with no fault, {}: {}",
                    if first.completed {
                        "raised a false alarm"
                    } else {
                        "did not finish"
                    },
                    first.faults.join("; ")
                );
            }
            look_pa = first.look_pa;
        }
        let mut watch = if args.browser {
            Some(BannerWatch::start(&addr, TOKEN)?)
        } else {
            None
        };
        let mut outcomes = Vec::new();
        let bar = bars.add(crate::progress::bar(scenarios.len() as u64, "bench faults"));
        for s in scenarios {
            let began = Instant::now();
            recover(&addr, TOKEN)?;
            bar.set_message(format!("{} ({})", s.name, s.during.name()));
            bar.inc(1);
            let at = Instant::now();
            let (code, detection_s, peak, over) = if s.during.in_pick_and_place() {
                run_carry(&addr, &s, limits, look_pa.as_deref())?
            } else {
                run_one(&addr, &s, limits)?
            };
            // The fault stays raised until the next scenario's recovery: the page has until then to
            // draw its banner. Beside a loaded suite, a starved Chromium once took longer than the
            // fixed 300 ms this waited (CI, stop 38: the first scenario's banner "missed").
            let banner = watch
                .as_ref()
                .map(|w| code.as_deref().is_some_and(|c| w.saw(c, at, BANNER_WITHIN)));
            if banner == Some(false) {
                if let Some(w) = watch.as_mut() {
                    w.check_alive()?;
                }
            }
            outcomes.push(Outcome {
                kind: s.name.to_string(),
                during: s.during.name(),
                fault: s.fault.clone(),
                budget_s: s.budget_s,
                code,
                detection_s,
                peak_true_pa: peak,
                limit_pa: limits[s.chamber],
                worst_over_limit_pa: over,
                in_recording: false,
                banner,
                seconds: began.elapsed().as_secs_f64(),
            });
        }
        bar.finish_and_clear();
        recover(&addr, TOKEN)?;
        // After the servo-move faults, on the same console: a pick and place that must go clean.
        let clean = if then_clean { Some(run_clean(&addr)?) } else { None };
        drop(watch);
        Ok((outcomes, clean))
    };
    let (mut outcomes, clean) = scenarios_run().map_err(|e| console.explain(e))?;
    // SIGTERM: the console vents and closes its recording; then read the events back.
    drop(console);
    let file = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.extension().is_some_and(|x| x == "rrd"))
        .context("the console left no recording")?;
    let events = recorded_events(&file)?;
    for o in &mut outcomes {
        o.in_recording = o
            .code
            .as_deref()
            .is_some_and(|c| events.contains(&format!("fault {c}")));
    }
    Ok((outcomes, clean, file))
}

pub fn run(config_files: &[PathBuf], args: &FaultsBenchArgs) -> anyhow::Result<()> {
    let config = crate::config::load(config_files)?;
    if let Some(n) = args.random {
        let seed = args.seed.unwrap_or_else(rand::random);
        let report = random::run_random(&config, n as usize, seed)?;
        super::emit(&report, args.json)?;
        if !report.passed() {
            bail!("the randomised campaign (seed {seed}) failed its goals");
        }
        return Ok(());
    }
    let model = softarm_hardware::model::RobotModel::new(&config.robot)?;
    let margin = config.control.pressure_margin_pa;
    let limits = [
        model.max_backbone_pa() + margin,
        model.max_spam_pa() + margin,
        model.max_spam_pa() + margin,
        model.max_spam_pa() + margin,
    ];
    let dir = std::env::temp_dir().join(format!("softarm-faults-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let chosen = |all: Vec<Scenario>| -> Vec<Scenario> {
        let only = args.only.as_deref().map(str::to_lowercase);
        all.into_iter()
            .filter(|s| {
                only.as_deref()
                    .is_none_or(|o| s.name.to_lowercase().contains(o) || s.during.name().contains(o))
            })
            .collect()
    };
    let wanted = |p: PhaseName| args.phase.is_none_or(|only| only == p);
    let (moves, mut carries) = (chosen(scenarios()), chosen(carry_scenarios()));
    let moves = if wanted(PhaseName::Moves) { moves } else { Vec::new() };
    carries.retain(|_| wanted(PhaseName::Pick));
    let mut left_out = Vec::new();
    if args.quick {
        carries.retain(|s| {
            let keep = !s.told_by_the_signal();
            if !keep {
                left_out.push(format!("{} ({})", s.name, s.during.name()));
            }
            keep
        });
    }
    if moves.is_empty() && carries.is_empty() {
        bail!(
            "--only {:?} matches no fault kind in the phase chosen",
            args.only.as_deref().unwrap_or("")
        );
    }
    // Both phases run the console as it ships, set up as an operator sets it up: the observer's
    // curves identified first (of a simulated robot of the same config: it sees its readings
    // only), unless told otherwise.
    let mut files = config_files.to_vec();
    if !args.unidentified {
        std::fs::create_dir_all(&dir)?;
        let curves = dir.join("observer-curves.json");
        crate::simulator::identify_observer(&config)
            .and_then(|id| Ok(id.curves.write(&curves)?))
            .map_err(|e| anyhow::anyhow!("identifying the observer: {e}"))?;
        let overlay = dir.join("observer.toml");
        std::fs::write(
            &overlay,
            format!(
                "[control]\nobserver_curves = {}\n",
                toml::Value::String(curves.display().to_string())
            ),
        )?;
        files.push(overlay);
    } else {
        // Not even the sim backend's own identification at start: the observer learns in use.
        std::fs::create_dir_all(&dir)?;
        let overlay = dir.join("unidentified.toml");
        std::fs::write(&overlay, "[control]\nobserver_identify_at_start = false\n")?;
        files.push(overlay);
    }
    let config_files = files.as_slice();
    // The two phases on two consoles at once: each waits on its robot in real time far more
    // than it computes, and neither console sees the other's.
    let bars = indicatif::MultiProgress::new();
    let began = Instant::now();
    let (bars, dir) = (&bars, &dir);
    let (moved, carried) = std::thread::scope(|scope| {
        let phase = |name: &'static str, sub: &'static str, scenarios: Vec<Scenario>, then_clean: bool| {
            (!scenarios.is_empty()).then(|| {
                scope.spawn(move || {
                    let started = Instant::now();
                    run_phase(config_files, &dir.join(sub), scenarios, args, limits, then_clean, bars)
                        .map(|p| (name, p, started.elapsed().as_secs_f64()))
                })
            })
        };
        let moved = phase("servo moves", "moves", moves, args.only.is_none());
        let carried = phase("pick and place", "pick", carries, false);
        let join = |h: Option<std::thread::ScopedJoinHandle<'_, TimedPhase>>| {
            h.map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("a phase of the campaign panicked")))
            })
            .transpose()
        };
        (join(moved), join(carried))
    });
    let (mut outcomes, mut clean_pick_and_place, mut recordings, mut phase_seconds) =
        (Vec::new(), None, Vec::new(), Vec::new());
    for (name, (phase_outcomes, clean, file), seconds) in [moved?, carried?].into_iter().flatten() {
        outcomes.extend(phase_outcomes);
        clean_pick_and_place = clean_pick_and_place.or(clean);
        recordings.push(file.display().to_string());
        phase_seconds.push((name, seconds));
    }
    phase_seconds.push(("in all, the phases at once", began.elapsed().as_secs_f64()));
    let all_passed = outcomes.iter().all(Outcome::passed) && clean_pick_and_place.as_ref().is_none_or(CleanRun::passed);
    super::emit(
        &FaultsReport {
            outcomes,
            clean_pick_and_place,
            all_passed,
            recordings,
            phase_seconds,
            left_out,
        },
        args.json,
    )?;
    let _ = std::fs::remove_dir_all(dir);
    if !all_passed {
        bail!("the fault campaign failed: see the table");
    }
    Ok(())
}
