//! The paper's model figures drawn with plotters: Fig. 6 (a)-(d) for an sPAM geometry, and a
//! Fig. 10 style workspace picture. Each chart is described once and rendered to PNG and SVG.

use anyhow::{anyhow, Context};
use plotters::coord::Shift;
use plotters::prelude::*;
use softarm_hardware::model::spam::{ppam_zero_tension, slender_limit_eps_max, SPRING_FIT_EPS};
use softarm_hardware::model::{SpamGeometry, Workspace};
use std::path::{Path, PathBuf};

pub(super) const PALETTE: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

/// One line on a chart.
pub(super) struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
    pub dashed: bool,
}

/// A line chart in data units.
pub(super) struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
}

impl Chart {
    fn bounds(&self) -> ((f64, f64), (f64, f64)) {
        let pts = self.series.iter().flat_map(|s| s.points.iter());
        let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for &(x, y) in pts.filter(|p| p.0.is_finite() && p.1.is_finite()) {
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
        }
        let pad = |a: f64, b: f64| {
            let d = if b > a { 0.05 * (b - a) } else { 1.0 };
            (a - d, b + d)
        };
        (pad(x0, x1), pad(y0, y1))
    }

    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> anyhow::Result<()>
    where
        DB::ErrorType: 'static,
    {
        area.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
        let ((x0, x1), (y0, y1)) = self.bounds();
        let mut chart = ChartBuilder::on(area)
            .caption(&self.title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        for s in &self.series {
            let style = ShapeStyle::from(&s.color).stroke_width(2);
            let annotation = if s.dashed {
                chart
                    .draw_series(DashedLineSeries::new(s.points.iter().copied(), 6, 4, style))
                    .map_err(|e| anyhow!("{e}"))?
            } else {
                chart
                    .draw_series(LineSeries::new(s.points.iter().copied(), style))
                    .map_err(|e| anyhow!("{e}"))?
            };
            if !s.label.is_empty() {
                let color = s.color;
                annotation
                    .label(&s.label)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
            }
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        area.present().map_err(|e| anyhow!("{e}"))?;
        Ok(())
    }
}

/// Draws into an RGB buffer and writes it to `path` as a PNG, with the `png` crate the rest of
/// softarm uses (plotters' own encoder would build a second version of `image`).
fn bitmap(
    path: &Path,
    (width, height): (u32, u32),
    draw: impl FnOnce(DrawingArea<BitMapBackend<'_>, Shift>) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let mut rgb = vec![0_u8; width as usize * height as usize * 3];
    draw(BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area())?;
    write_png(path, width, height, &rgb)
}

/// Writes 8-bit RGB pixels as a PNG.
pub fn write_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> anyhow::Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).with_context(|| format!("cannot create {}", parent.display()))?;
    }
    let file = std::fs::File::create(path).with_context(|| format!("cannot write {}", path.display()))?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().context("png header")?;
    writer.write_image_data(rgb).context("png data")?;
    Ok(())
}

/// Renders a chart to DIR/STEM.png and DIR/STEM.svg.
pub(super) fn render_chart(chart: &Chart, dir: &Path, stem: &str) -> anyhow::Result<Vec<PathBuf>> {
    let png = dir.join(format!("{stem}.png"));
    let svg = dir.join(format!("{stem}.svg"));
    bitmap(&png, (800, 560), |area| chart.draw(&area)).with_context(|| format!("drawing {}", png.display()))?;
    chart
        .draw(&SVGBackend::new(&svg, (800, 560)).into_drawing_area())
        .with_context(|| format!("drawing {}", svg.display()))?;
    Ok(vec![png, svg])
}

pub(super) fn dotted_vertical(x: f64, y: (f64, f64), color: RGBColor) -> Series {
    Series {
        label: String::new(),
        points: vec![(x, y.0), (x, y.1)],
        color,
        dashed: true,
    }
}

/// The o-ring radii Fig. 6 (b) and (c) compare: half, the given and double the given radius.
fn radii(g: &SpamGeometry) -> Vec<f64> {
    [0.5, 1.0, 2.0]
        .iter()
        .map(|f| f * g.oring_radius_m)
        .filter(|r| 2.0 * r < g.d_tube())
        .collect()
}

/// Writes Fig. 6 (a)-(d) for `g` into `dir`, the tension curve (d) at `pressure_pa`.
pub fn fig6(g: &SpamGeometry, pressure_pa: f64, dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut written = Vec::new();

    // (a) PPAM zero-tension contraction against slenderness l0/R.
    let aspect: Vec<f64> = (1..=200).map(|i| 0.5 * f64::from(i)).collect();
    let curve = aspect
        .iter()
        .filter_map(|&a| ppam_zero_tension(a).ok().map(|s| (a, s.eps)))
        .collect();
    let limit = slender_limit_eps_max();
    let a = Chart {
        title: "(a) PPAM zero-tension contraction".into(),
        x_label: "aspect ratio l0 / R".into(),
        y_label: "eps_max".into(),
        series: vec![
            Series {
                label: "PPAM model".into(),
                points: curve,
                color: PALETTE[0],
                dashed: false,
            },
            Series {
                label: format!("slender limit {limit:.4}"),
                points: vec![(0.5, limit), (100.0, limit)],
                color: BLACK,
                dashed: true,
            },
        ],
    };
    written.extend(render_chart(&a, dir, "fig6a")?);

    // (b) bulge diameter against spacing, for several o-ring radii, with the tube's diameter.
    let max_l0 = 3.0 * g.optimal().0.max(g.spacing_m);
    let spacings: Vec<f64> = (1..=150).map(|i| max_l0 * f64::from(i) / 150.0).collect();
    let mut series = Vec::new();
    for (i, &r) in radii(g).iter().enumerate() {
        let pts = spacings
            .iter()
            .filter_map(|&l0| {
                ppam_zero_tension(l0 / r)
                    .ok()
                    .map(|s| (l0 * 1e3, s.bulge_diameter(r) * 1e3))
            })
            .filter(|p| p.1 < 3.0 * g.d_tube() * 1e3)
            .collect();
        series.push(Series {
            label: format!("R = {:.2} mm", r * 1e3),
            points: pts,
            color: PALETTE[i],
            dashed: false,
        });
    }
    let tube = g.d_tube() * 1e3;
    series.push(Series {
        label: format!("D_tube = {tube:.1} mm"),
        points: vec![(0.0, tube), (max_l0 * 1e3, tube)],
        color: BLACK,
        dashed: true,
    });
    let b = Chart {
        title: "(b) bulge diameter at zero tension".into(),
        x_label: "o-ring spacing l0 (mm)".into(),
        y_label: "D_bulge (mm)".into(),
        series,
    };
    written.extend(render_chart(&b, dir, "fig6b")?);

    // (c) the sPAM's own contraction, with the optimal spacing of each radius dotted.
    let mut series = Vec::new();
    for (i, &r) in radii(g).iter().enumerate() {
        let pts: Vec<(f64, f64)> = spacings
            .iter()
            .filter_map(|&l0| {
                SpamGeometry::new(g.width_m, r, l0)
                    .and_then(|s| s.analyse())
                    .ok()
                    .map(|a| (l0 * 1e3, a.eps_max))
            })
            .collect();
        let Ok(geometry) = SpamGeometry::new(g.width_m, r, g.spacing_m) else {
            continue;
        };
        series.push(Series {
            label: format!("R = {:.2} mm", r * 1e3),
            points: pts,
            color: PALETTE[i],
            dashed: false,
        });
        series.push(dotted_vertical(
            geometry.optimal().0 * 1e3,
            (0.0, geometry.optimal().1.eps),
            PALETTE[i],
        ));
    }
    let c = Chart {
        title: "(c) sPAM zero-tension contraction".into(),
        x_label: "o-ring spacing l0 (mm)".into(),
        y_label: "eps_max".into(),
        series,
    };
    written.extend(render_chart(&c, dir, "fig6c")?);

    // (d) tension against contraction, normalised by pi p R^2, with the linear spring fit.
    let norm = std::f64::consts::PI * pressure_pa * g.oring_radius_m.powi(2);
    let curve: Vec<(f64, f64)> = g
        .tension_curve(pressure_pa, 120)?
        .into_iter()
        .map(|(e, t)| (e, t / norm))
        .collect();
    let spring = g.spring_fit()?;
    // The fitted line, over its range and on to its zero (l = l_eq).
    let line = |eps: f64| {
        spring.stiffness_n_per_m_pa * pressure_pa * (g.spacing_m * (1.0 - eps) - spring.rest_length_m) / norm
    };
    let eps_eq = 1.0 - spring.rest_length_m / g.spacing_m;
    let from = 0.5 * SPRING_FIT_EPS.0;
    let fit = vec![(from, line(from)), (eps_eq, 0.0)];
    let d = Chart {
        title: format!("(d) tension at {:.1} kPa", pressure_pa / 1e3),
        x_label: "contraction eps".into(),
        y_label: "F / (pi p R^2)".into(),
        series: vec![
            Series {
                label: "PPAM model (Eq. 4)".into(),
                points: curve,
                color: PALETTE[0],
                dashed: false,
            },
            Series {
                label: format!(
                    "linear fit over eps {}-{} (r^2 {:.3})",
                    SPRING_FIT_EPS.0, SPRING_FIT_EPS.1, spring.r_squared
                ),
                points: fit,
                color: PALETTE[1],
                dashed: true,
            },
        ],
    };
    written.extend(render_chart(&d, dir, "fig6d")?);
    Ok(written)
}

fn draw_workspace<DB: DrawingBackend>(
    area: DrawingArea<DB, Shift>,
    ws: &Workspace,
    backbone_pa: f64,
    soft: Option<&Workspace>,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    area.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let area = area
        .titled(
            &format!("Reachable tip positions (backbone {:.1} kPa)", backbone_pa / 1e3),
            ("sans-serif", 22),
        )
        .map_err(|e| anyhow!("{e}"))?;
    let panels = area.split_evenly((1, 2));
    let all: Vec<[f64; 3]> = ws
        .tips_m
        .iter()
        .chain(soft.iter().flat_map(|s| s.tips_m.iter()))
        .copied()
        .collect();
    let extent = all.iter().flat_map(|t| t.iter()).fold(0.05_f64, |m, v| m.max(v.abs())) * 1.05;
    let views: [(&str, usize, usize, (f64, f64)); 2] = [
        ("top view", 0, 1, (-extent, extent)),
        ("side view", 0, 2, (-extent, extent)),
    ];
    for (panel, (name, xi, yi, range)) in panels.iter().zip(views) {
        let y_range = if yi == 2 {
            (all.iter().map(|t| t[2]).fold(0.0_f64, f64::min) - 0.02, extent)
        } else {
            range
        };
        let mut chart = ChartBuilder::on(panel)
            .caption(name, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(50)
            .build_cartesian_2d(range.0..range.1, y_range.0..y_range.1)
            .map_err(|e| anyhow!("{e}"))?;
        let axis = ["x (m)", "y (m)", "z (m)"];
        chart
            .configure_mesh()
            .x_desc(axis[xi])
            .y_desc(axis[yi])
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        if let Some(soft) = soft {
            let light = RGBColor(200, 200, 200);
            chart
                .draw_series(
                    soft.tips_m
                        .iter()
                        .map(|t| Circle::new((t[xi], t[yi]), 2, light.filled())),
                )
                .map_err(|e| anyhow!("{e}"))?
                .label("backbone 0 kPa (softer)")
                .legend(move |(x, y)| Circle::new((x, y), 4, light.filled()));
        }
        let dark = RGBColor(80, 80, 80);
        chart
            .draw_series(ws.tips_m.iter().map(|t| Circle::new((t[xi], t[yi]), 2, dark.filled())))
            .map_err(|e| anyhow!("{e}"))?
            .label(format!("backbone {:.1} kPa", backbone_pa / 1e3))
            .legend(move |(x, y)| Circle::new((x, y), 4, dark.filled()));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
    }
    area.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// Writes a Fig. 10 style picture of the workspace to `file` (.svg, otherwise PNG).
pub fn workspace(ws: &Workspace, backbone_pa: f64, soft: Option<&Workspace>, file: &Path) -> anyhow::Result<()> {
    if let Some(parent) = file.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).with_context(|| format!("cannot create {}", parent.display()))?;
    }
    let size = (1200, 600);
    let svg = file.extension().is_some_and(|e| e.eq_ignore_ascii_case("svg"));
    if svg {
        draw_workspace(SVGBackend::new(file, size).into_drawing_area(), ws, backbone_pa, soft)
    } else {
        bitmap(file, size, |area| draw_workspace(area, ws, backbone_pa, soft))
    }
    .with_context(|| format!("drawing {}", file.display()))
}

/// Fig. 11 (c)-(d): the servo's pixel error after a step, against the time-optimal input, and
/// the commanded and measured sPAM pressures.
pub fn fig11(exp: &crate::lab::experiment::StepExperiment, dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let norm = |t: &crate::lab::experiment::StepTrace| {
        t.time_s
            .iter()
            .zip(&t.error_px)
            .map(|(t, e)| (*t, e[0].hypot(e[1])))
            .collect::<Vec<_>>()
    };
    let step = exp.step_px();
    let mut files = render_chart(
        &Chart {
            title: format!("Step of {step:.0} px: pixel error"),
            x_label: "time after the step (s)".into(),
            y_label: "|error| (px)".into(),
            series: vec![
                Series {
                    label: "visual servo".into(),
                    points: norm(&exp.servo),
                    color: PALETTE[0],
                    dashed: false,
                },
                Series {
                    label: "time-optimal open-loop input (bang-bang, searched)".into(),
                    points: norm(&exp.optimum),
                    color: PALETTE[1],
                    dashed: false,
                },
                Series {
                    label: "final pressures at once (PI step)".into(),
                    points: norm(&exp.pi_step),
                    color: PALETTE[3],
                    dashed: true,
                },
                Series {
                    label: "the paper's law (constant J, fixed gain)".into(),
                    points: norm(&exp.paper_law),
                    color: PALETTE[2],
                    dashed: false,
                },
                Series {
                    label: "5 % of the step".into(),
                    points: vec![
                        (0.0, 0.05 * step),
                        (*exp.servo.time_s.last().unwrap_or(&1.0), 0.05 * step),
                    ],
                    color: RGBColor(120, 120, 120),
                    dashed: true,
                },
            ],
        },
        dir,
        "fig11c_error",
    )?;
    let mut series = Vec::new();
    for i in 0..3 {
        let t = &exp.servo.time_s;
        series.push(Series {
            label: format!("sPAM {} command", i + 1),
            points: t
                .iter()
                .zip(&exp.servo.command_pa)
                .map(|(t, p)| (*t, p[i] * 1e-3))
                .collect(),
            color: PALETTE[i + 1],
            dashed: true,
        });
        series.push(Series {
            label: format!("sPAM {} measured", i + 1),
            points: t
                .iter()
                .zip(&exp.servo.measured_pa)
                .map(|(t, p)| (*t, p[i] * 1e-3))
                .collect(),
            color: PALETTE[i + 1],
            dashed: false,
        });
    }
    files.extend(render_chart(
        &Chart {
            title: "Step: sPAM pressures under the servo".into(),
            x_label: "time after the step (s)".into(),
            y_label: "pressure (kPa)".into(),
            series,
        },
        dir,
        "fig11d_pressures",
    )?);
    Ok(files)
}
