//! `softarm bench ...`: timing figures printed by the binary itself, so anyone can rerun them.
//!
//! `bench fk` is one half of a same-run comparison; `benches/compare_scipy.py` runs it and then
//! times scipy's fsolve on the same equations.

use clap::Args;
use serde_json::json;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, Args)]
pub struct FkBenchArgs {
    /// Random pressure triples to solve (in [0, sPAM limit]^3, at the nominal backbone pressure).
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u32).range(1..=10_000_000))]
    pub samples: u32,
    /// How many times the whole set is solved; the median over repeats is reported.
    #[arg(long, default_value_t = 15, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub repeats: u32,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long)]
    pub json: bool,
}

pub fn fk(config_files: &[PathBuf], args: &FkBenchArgs) -> anyhow::Result<()> {
    let model = super::model::load_model(config_files)?;
    let backbone = model.nominal_backbone_pa();
    let params = model.params_at(backbone)?;
    let ws = softarm_hardware::model::workspace(&params, args.samples as usize, model.max_spam_pa(), args.seed)?;
    let mut per_solve_us = Vec::with_capacity(args.repeats as usize);
    let mut iterations = 0usize;
    for _ in 0..args.repeats {
        let start = Instant::now();
        for p in &ws.pressures_pa {
            iterations += std::hint::black_box(params.solve(std::hint::black_box(*p))?).iterations;
        }
        per_solve_us.push(start.elapsed().as_secs_f64() * 1e6 / f64::from(args.samples));
    }
    per_solve_us.sort_by(f64::total_cmp);
    let median = per_solve_us[per_solve_us.len() / 2];
    let value = json!({
        "samples": args.samples,
        "repeats": args.repeats,
        "backbone_pa": backbone,
        "max_pressure_pa": model.max_spam_pa(),
        "median_us_per_solve": median,
        "min_us_per_solve": per_solve_us[0],
        "mean_newton_iterations": iterations as f64 / f64::from(args.samples * args.repeats),
        "params": serde_json::to_value(params)?,
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&value)?);
    } else {
        println!("fk: median {median:.3} us per solve over {} repeats of {} random triples", args.repeats, args.samples);
    }
    Ok(())
}
