//! Where a scenario's servo move aims: a feature that sPAM 1 fills (or lets down) to reach, or
//! for a dead supply, the one whose move asks a chamber for the most air.

use super::{get_json, state, TOKEN};
use anyhow::Context as _;
use serde_json::Value;

/// A feature for the servo to move to: the one furthest against sPAM 1's column of the image
/// Jacobian (the servo's own calibration), so that sPAM 1 fills during the move (the servo
/// moves the feature to the centre: a feature along the column is reached by letting sPAM 1
/// down); with `fill` false, the one furthest along it.
pub(super) fn target(addr: &str, fill: bool) -> anyhow::Result<(f64, f64, String)> {
    let s = state(addr)?;
    let j = &s["servo"]["jacobian_px_per_pa"];
    let column = (j[0][0].as_f64().unwrap_or(0.0), j[1][0].as_f64().unwrap_or(0.0));
    let (cw, ch) = (
        s["camera"]["width"].as_f64().unwrap_or(640.0) / 2.0,
        s["camera"]["height"].as_f64().unwrap_or(480.0) / 2.0,
    );
    let sign = if fill { -1.0 } else { 1.0 };
    let along = |f: &Value| {
        sign * ((f["u"].as_f64().unwrap_or(cw) - cw) * column.0 + (f["v"].as_f64().unwrap_or(ch) - ch) * column.1)
    };
    let f = best_inside(addr, (cw, ch), along)?;
    let (u, v) = (f["u"].as_f64().unwrap_or(cw), f["v"].as_f64().unwrap_or(ch));
    let told = format!(
        "target ({u:.0}, {v:.0}) px, {:.0} px along sPAM 1's column ({:.2e}, {:.2e}) px/Pa of J {j}, at sPAMs {}",
        along(&f) / column.0.hypot(column.1).max(1e-12),
        column.0,
        column.1,
        s["pressure_pa"]["spam"]
    );
    Ok((u, v, told))
}

/// For a dead supply, from the servo's rest with every sPAM at its floor `floor_pa` (a rest
/// the chambers' fill check sees, above `control.fill_check_from_pa`): the feature in view
/// whose move needs the most air. From the floor every move fills: the servo's step
/// J+ (centre - feature), its smallest pressure held at the floor, raises the rest. Answers the
/// feature, the biggest fill that step asks of a chamber, Pa, and what it was told.
pub(super) fn fill_target(addr: &str, floor_pa: f64) -> anyhow::Result<(f64, f64, f64, String)> {
    let s = state(addr)?;
    let rows: Vec<Vec<f64>> =
        serde_json::from_value(s["servo"]["jacobian_px_per_pa"].clone()).context("the state has no image Jacobian")?;
    let j = nalgebra::Matrix2x3::from_fn(|r, c| rows.get(r).and_then(|row| row.get(c)).copied().unwrap_or(0.0));
    let pinv = j
        .pseudo_inverse(1e-12)
        .map_err(|e| anyhow::anyhow!("the image Jacobian {rows:?} has no pseudo-inverse: {e}"))?;
    let (cw, ch) = (
        s["camera"]["width"].as_f64().unwrap_or(640.0) / 2.0,
        s["camera"]["height"].as_f64().unwrap_or(480.0) / 2.0,
    );
    let fill = |f: &Value| {
        let to_centre = nalgebra::Vector2::new(cw - f["u"].as_f64().unwrap_or(cw), ch - f["v"].as_f64().unwrap_or(ch));
        let dp = pinv * to_centre;
        // The servo keeps its smallest pressure at the floor: the others rise by the rest.
        (dp.add_scalar(-dp.min())).max()
    };
    let best = best_inside(addr, (cw, ch), fill)?;
    let (u, v, need) = (
        best["u"].as_f64().unwrap_or(cw),
        best["v"].as_f64().unwrap_or(ch),
        fill(&best),
    );
    let told = format!(
        "target ({u:.0}, {v:.0}) px, which asks {need:.0} Pa more of a chamber from the floor {floor_pa:.0} Pa by J {rows:?} px/Pa, at sPAMs {}",
        s["pressure_pa"]["spam"]
    );
    Ok((u, v, need, told))
}

/// The feature of the newest frame, well inside the image circle, that scores highest. (One
/// at the circle's rim, as the table's mat comes into view once sPAM 1 pulls, is lost at the
/// first frame.) `centre`: the image's centre, px.
fn best_inside(addr: &str, (cw, ch): (f64, f64), score: impl Fn(&Value) -> f64) -> anyhow::Result<Value> {
    let inside = |f: &Value| (f["u"].as_f64().unwrap_or(cw) - cw).hypot(f["v"].as_f64().unwrap_or(ch) - ch) < 0.75 * ch;
    get_json(addr, "/api/features", TOKEN)?
        .as_array()
        .and_then(|a| {
            a.iter()
                .filter(|f| inside(f))
                .max_by(|a, b| score(a).total_cmp(&score(b)))
        })
        .cloned()
        .context("no feature in view to servo to")
}
