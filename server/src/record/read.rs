//! Reading a recording back for identification (`softarm model identify --from-recording`):
//! the measured pressures and the tracked tip, and from them one sample per rest of the arm.
//!
//! The file is decoded into rerun's chunk store and read chunk by chunk. A lab records a
//! session with a tracker on the tip (`POST /api/tracker` from its script, or the simulator's
//! tracker), holds the arm at a set of poses, and identifies its robot from the file.

use rerun::external::re_chunk_store::{ChunkStore, ChunkStoreConfig};
use rerun::TimelineName;
use softarm_hardware::model::Sample;
use std::path::Path;

/// The entity paths read, as the recorder writes them.
const PRESSURES: [&str; 4] = [
    "pressure/measured/backbone",
    "pressure/measured/spam1",
    "pressure/measured/spam2",
    "pressure/measured/spam3",
];
const TRACKER: &str = "tracker/tip";

/// What a recording holds for identification, each series in time order (s).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Session {
    /// Measured backbone and sPAM pressures: (time, Pa).
    pub pressure: [Vec<(f64, f64)>; 4],
    /// Tracker readings: (time, position in the robot frame, m).
    pub tracker: Vec<(f64, [f64; 3])>,
}

/// The chunk stores of an `.rrd` file.
fn open(path: &Path) -> anyhow::Result<Vec<ChunkStore>> {
    use anyhow::Context as _;
    let mut file = std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    Ok(ChunkStore::from_rrd_reader(&ChunkStoreConfig::DEFAULT, &mut file)
        .with_context(|| format!("{} is not a rerun recording", path.display()))?
        .into_values()
        .collect())
}

/// One sample of the recorded H.264 stream.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoSample {
    pub time_s: f64,
    /// Annex B: the frame's NAL units, with SPS and PPS before a keyframe.
    pub bytes: Vec<u8>,
    pub keyframe: bool,
}

/// The samples of `camera/video`, in time order (the recording's H.264 stream, whole).
pub fn read_video(path: &Path) -> anyhow::Result<Vec<VideoSample>> {
    let time = TimelineName::from_static_str("time");
    let sample = rerun::VideoStream::descriptor_sample().component;
    let keyframe = rerun::VideoStream::descriptor_is_keyframe().component;
    let mut out = Vec::new();
    for store in &open(path)? {
        for chunk in store
            .iter_physical_chunks()
            .filter(|c| c.entity_path().to_string().trim_start_matches('/') == "camera/video")
        {
            let times = chunk
                .iter_component_indices(time, sample)
                .map(|(t, _)| t.as_i64() as f64 * 1e-9);
            let bytes = chunk.iter_slices::<&[u8]>(sample);
            let keys = chunk
                .iter_slices::<bool>(keyframe)
                .map(|k| !k.is_empty() && k.value(0))
                .chain(std::iter::repeat(false));
            out.extend(times.zip(bytes).zip(keys).filter_map(|((t, b), k)| {
                b.first().map(|b| VideoSample {
                    time_s: t,
                    bytes: b.to_vec(),
                    keyframe: k,
                })
            }));
        }
    }
    out.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
    Ok(out)
}

/// Reads the pressures and the tracked tip out of an `.rrd` file.
pub fn read_session(path: &Path) -> anyhow::Result<Session> {
    let stores = open(path)?;
    let time = TimelineName::from_static_str("time");
    let scalars = rerun::Scalars::descriptor_scalars().component;
    let positions = rerun::Points3D::descriptor_positions().component;
    let mut session = Session::default();
    for store in &stores {
        for chunk in store.iter_physical_chunks() {
            let entity = chunk.entity_path().to_string();
            let entity = entity.trim_start_matches('/');
            if let Some(i) = PRESSURES.iter().position(|p| *p == entity) {
                let times = chunk
                    .iter_component_indices(time, scalars)
                    .map(|(t, _)| t.as_i64() as f64 * 1e-9);
                let values = chunk.iter_slices::<f64>(scalars);
                session.pressure[i].extend(times.zip(values).filter_map(|(t, v)| v.first().map(|v| (t, *v))));
            } else if entity == TRACKER {
                let times = chunk
                    .iter_component_indices(time, positions)
                    .map(|(t, _)| t.as_i64() as f64 * 1e-9);
                let values = chunk.iter_slices::<[f32; 3]>(positions);
                session.tracker.extend(
                    times
                        .zip(values)
                        .filter_map(|(t, v)| v.first().map(|p| (t, p.map(f64::from)))),
                );
            }
        }
    }
    for series in &mut session.pressure {
        series.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    session.tracker.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(session)
}

/// When the arm counts as at rest: over the last `window_s` before a tracker reading, every
/// pressure stayed within `pressure_band_pa` and the readings within `tip_band_m` of their mean
/// (the tracker's noise is about 1.4 mm RMS).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rest {
    pub window_s: f64,
    pub pressure_band_pa: f64,
    pub tip_band_m: f64,
    /// Readings a rest needs to count.
    pub min_readings: usize,
}

impl Default for Rest {
    fn default() -> Self {
        Self {
            window_s: 1.0,
            pressure_band_pa: 1000.0,
            tip_band_m: 0.006,
            min_readings: 5,
        }
    }
}

/// One sample per rest of the arm: the mean pressures and the mean tracked tip over the rest,
/// with its mean backbone pressure.
pub fn rest_samples(session: &Session, rest: &Rest) -> Vec<(Sample, f64)> {
    let window = |series: &[(f64, f64)], t: f64| -> Option<(f64, f64, f64)> {
        let from = series.partition_point(|p| p.0 < t - rest.window_s);
        let to = series.partition_point(|p| p.0 <= t);
        let part = &series[from..to];
        if part.len() < 2 {
            return None;
        }
        let (lo, hi) = part.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.1), hi.max(p.1))
        });
        Some((lo, hi, part.iter().map(|p| p.1).sum::<f64>() / part.len() as f64))
    };
    let still = |i: usize| -> Option<[f64; 4]> {
        let t = session.tracker[i].0;
        let mut means = [0.0; 4];
        for (k, series) in session.pressure.iter().enumerate() {
            let (lo, hi, mean) = window(series, t)?;
            if hi - lo > rest.pressure_band_pa {
                return None;
            }
            means[k] = mean;
        }
        let from = session.tracker.partition_point(|p| p.0 < t - rest.window_s);
        let recent = &session.tracker[from..=i];
        let mean = mean_point(recent.iter().map(|r| r.1));
        recent
            .iter()
            .all(|r| distance(r.1, mean) <= rest.tip_band_m)
            .then_some(means)
    };
    let mut out = Vec::new();
    let mut run: Vec<([f64; 4], [f64; 3])> = Vec::new();
    let mut close = |run: &mut Vec<([f64; 4], [f64; 3])>| {
        if run.len() >= rest.min_readings {
            let n = run.len() as f64;
            let p: [f64; 4] = std::array::from_fn(|k| run.iter().map(|r| r.0[k]).sum::<f64>() / n);
            let tip = mean_point(run.iter().map(|r| r.1));
            // A vented chamber reads noise around zero gauge; its mean may fall a little below.
            out.push((
                Sample {
                    pressures_pa: softarm_hardware::rig::spams(&p).map(|v| v.max(0.0)),
                    tip_m: tip,
                },
                p[0],
            ));
        }
        run.clear();
    };
    for i in 0..session.tracker.len() {
        match still(i) {
            // A rest ends where the pressures move off it.
            Some(p)
                if run
                    .last()
                    .is_none_or(|r| (0..4).all(|k| (r.0[k] - p[k]).abs() <= rest.pressure_band_pa)) =>
            {
                run.push((p, session.tracker[i].1))
            }
            Some(p) => {
                close(&mut run);
                run.push((p, session.tracker[i].1));
            }
            None => close(&mut run),
        }
    }
    close(&mut run);
    out
}

fn mean_point(points: impl Iterator<Item = [f64; 3]>) -> [f64; 3] {
    let (mut sum, mut n) = ([0.0; 3], 0.0);
    for p in points {
        for k in 0..3 {
            sum[k] += p[k];
        }
        n += 1.0;
    }
    sum.map(|s| s / f64::max(n, 1.0))
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two rests of 2 s with a move between them, pressures at 500 Hz and the tracker at 20 Hz.
    fn session() -> Session {
        let mut s = Session::default();
        let pose = |t: f64| {
            if t < 2.0 {
                ([10_000.0, 5000.0, 0.0, 0.0], [0.05, 0.0, 0.4])
            } else if t < 2.5 {
                (
                    [10_000.0, 5000.0 + 10_000.0 * (t - 2.0), 0.0, 0.0],
                    [0.05 + (t - 2.0) * 0.1, 0.0, 0.4],
                )
            } else {
                ([10_000.0, 10_000.0, 3000.0, 0.0], [0.1, 0.02, 0.38])
            }
        };
        for k in 0..2500 {
            let t = k as f64 * 0.002;
            for c in 0..4 {
                s.pressure[c].push((t, pose(t).0[c] + if k % 2 == 0 { 40.0 } else { -40.0 }));
            }
        }
        for k in 0..100 {
            let t = k as f64 * 0.05;
            let wobble = if k % 2 == 0 { 0.001 } else { -0.001 };
            let tip = pose(t).1;
            s.tracker.push((t, [tip[0] + wobble, tip[1], tip[2] - wobble]));
        }
        s
    }

    #[test]
    fn each_rest_gives_one_averaged_sample_and_the_move_gives_none() {
        let samples = rest_samples(&session(), &Rest::default());
        assert_eq!(samples.len(), 2, "{samples:?}");
        let (first, backbone) = samples[0];
        assert!((backbone - 10_000.0).abs() < 1.0);
        assert!(
            (first.pressures_pa[0] - 5000.0).abs() < 5.0 && (first.tip_m[0] - 0.05).abs() < 1e-3,
            "{first:?}"
        );
        let (second, _) = samples[1];
        assert!(
            (second.pressures_pa[1] - 3000.0).abs() < 5.0 && (second.tip_m[1] - 0.02).abs() < 1e-3,
            "{second:?}"
        );
    }

    #[test]
    fn a_file_that_is_not_a_recording_is_an_error_that_names_it() {
        let path = std::env::temp_dir().join(format!("softarm-not-rrd-{}.rrd", std::process::id()));
        std::fs::write(&path, b"not a recording").unwrap();
        let e = read_session(&path).unwrap_err();
        assert!(format!("{e:#}").contains("softarm-not-rrd"), "{e:#}");
        let _ = std::fs::remove_file(&path);
    }
}
