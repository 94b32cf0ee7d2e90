//! The paper's figures (Figs. 2–6) as PNG files, drawn from a finished run.
//!
//! Figures are a shell over [`RunResult`]: they read the samples and tick metrics a run
//! already produced and nothing here feeds back into a run, so a figure can never change a
//! number in trajectory.csv or summary.json. The module is shaped around two helpers, one
//! that owns a PNG file (background, title, error mapping with the file name) and one that
//! draws a time-series panel, so that each figure is only the choice of what to plot.
//!
//! Text needs a TrueType font at run time (plotters' `ab_glyph` backend has none built in);
//! one is looked up under /usr/share/fonts and registered once per process.

use std::error::Error;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::{anyhow, bail, Context};
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use crate::lockstep::{RunResult, Sample};
use crate::metrics::formation_centroid;
use crate::mission::Mission;

/// Pixel size of every figure.
const SIZE: (u32, u32) = (1000, 750);
/// The family name the font is registered under and every text asks for.
const FONT: &str = "sans-serif";
/// The font tried first.
const PREFERRED_FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";
/// Where any other *.ttf is looked for.
const FONT_DIR: &str = "/usr/share/fonts";
/// Follower colours, in vehicle order (the leader is always black).
const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
];

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type Plot = Result<(), Box<dyn Error>>;

/// One curve of a panel.
struct Line {
    label: String,
    colour: RGBColor,
    points: Vec<(f64, f64)>,
}

/// Draw the paper's figures for a run into `dir`; returns the files written.
pub fn draw(dir: &Path, mission: &Mission, result: &RunResult) -> anyhow::Result<Vec<PathBuf>> {
    if result.samples.is_empty() {
        bail!("the run recorded no samples, so there is nothing to plot");
    }
    ensure_font()?;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create the figure directory {}", dir.display()))?;
    let tracks = tracks(mission, &result.samples);
    let mut written = Vec::new();

    let path = dir.join("fig2_trajectories_3d.png");
    trajectories(&path, mission, &tracks)?;
    written.push(path);

    let axes = [("fig3_x.png", "x", "NED, north"), ("fig4_y.png", "y", "NED, east"), ("fig5_z.png", "z", "NED, down")];
    for (k, (file, axis, frame)) in axes.into_iter().enumerate() {
        let path = dir.join(file);
        let title = format!("Fig. {} — {axis} position and velocity (mission \"{}\")", k + 3, mission.name);
        let position = vehicle_lines(mission, &tracks, |s| s.state.position_m[k]);
        let velocity = vehicle_lines(mission, &tracks, |s| s.state.velocity_mps[k]);
        render(&path, &title, |area| {
            let panels = area.split_evenly((2, 1));
            time_panel(&panels[0], &format!("{axis} (m, {frame})"), span(&position), None, &position)?;
            time_panel(&panels[1], &format!("v{axis} (m/s, {frame})"), span(&velocity), None, &velocity)
        })?;
        written.push(path);
    }

    let path = dir.join("fig6_centre_error.png");
    centre_error(&path, mission, result)?;
    written.push(path);
    Ok(written)
}

/// `quadform sweep --plot`: histograms of the runs' formation error p95 and closest approach
/// (cm), one panel each, in `path`. Non-finite values (diverged runs) are left out.
pub fn sweep_histograms(path: &Path, title: &str, error_p95_m: &[f64], closest_m: &[f64]) -> anyhow::Result<()> {
    ensure_font()?;
    render(path, title, |area| {
        let panels = area.split_evenly((2, 1));
        histogram(&panels[0], "formation error p95 (cm)", error_p95_m, PALETTE[0])?;
        histogram(&panels[1], "closest approach (cm)", closest_m, PALETTE[1])
    })
}

/// Counts of `values_m` (shown in cm) in about √n equal bins (between 5 and 50).
fn histogram(area: &Area<'_>, x_desc: &str, values_m: &[f64], colour: RGBColor) -> Plot {
    let cm: Vec<f64> = values_m.iter().filter(|v| v.is_finite()).map(|v| v * 100.0).collect();
    let range = padded(cm.iter().copied());
    let bins = ((cm.len() as f64).sqrt().round() as usize).clamp(5, 50);
    let bin_width = width(&range) / bins as f64;
    let mut counts = vec![0usize; bins];
    for v in &cm {
        counts[(((v - range.start) / bin_width) as usize).min(bins - 1)] += 1;
    }
    let top = counts.iter().copied().max().unwrap_or(0).max(1) as f64 * 1.1;
    let mut chart = ChartBuilder::on(area)
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(75)
        .build_cartesian_2d(range.clone(), 0.0..top)?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc("runs")
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .light_line_style(BLACK.mix(0.04))
        .draw()?;
    chart.draw_series(counts.iter().enumerate().filter(|(_, &c)| c > 0).map(|(k, &c)| {
        let x0 = range.start + k as f64 * bin_width;
        Rectangle::new([(x0, 0.0), (x0 + bin_width, c as f64)], colour.mix(0.8).filled())
    }))?;
    Ok(())
}

/// Each vehicle's samples, by vehicle index.
fn tracks<'a>(mission: &Mission, samples: &'a [Sample]) -> Vec<Vec<&'a Sample>> {
    let mut tracks = vec![Vec::new(); mission.vehicle_count()];
    for s in samples {
        if let Some(track) = tracks.get_mut(s.index) {
            track.push(s);
        }
    }
    tracks
}

fn colour(mission: &Mission, index: usize) -> RGBColor {
    if index == mission.leader {
        BLACK
    } else {
        PALETTE[index % PALETTE.len()]
    }
}

fn label(mission: &Mission, index: usize) -> String {
    let leader = if index == mission.leader { " (leader)" } else { "" };
    format!("vehicle {}{leader}", index + 1)
}

/// One line per vehicle of `value` against time.
fn vehicle_lines(mission: &Mission, tracks: &[Vec<&Sample>], value: impl Fn(&Sample) -> f64) -> Vec<Line> {
    tracks
        .iter()
        .enumerate()
        .map(|(i, track)| Line {
            label: label(mission, i),
            colour: colour(mission, i),
            points: track.iter().map(|s| (s.t_s, value(s))).collect(),
        })
        .collect()
}

/// Fig. 2: the 3-D paths, north and east flat and altitude (−z) up.
fn trajectories(path: &Path, mission: &Mission, tracks: &[Vec<&Sample>]) -> anyhow::Result<()> {
    // Plotters' 3-D y axis is the vertical one: points are (north, up, east).
    let point = |s: &Sample| (s.state.position_m.x, -s.state.position_m.z, s.state.position_m.y);
    let all: Vec<(f64, f64, f64)> = tracks.iter().flatten().map(|s| point(s)).collect();
    let north = padded(all.iter().map(|p| p.0));
    let up = padded(all.iter().map(|p| p.1));
    let east = padded(all.iter().map(|p| p.2));
    let title = format!("Fig. 2 — trajectories (mission \"{}\")", mission.name);
    render(path, &title, |area| {
        let mut chart =
            ChartBuilder::on(area).margin(20).build_cartesian_3d(north.clone(), up.clone(), east.clone())?;
        chart.with_projection(|mut pb| {
            pb.yaw = 0.6;
            pb.pitch = 0.35;
            pb.scale = 0.8;
            pb.into_matrix()
        });
        chart.configure_axes().label_style((FONT, 13)).light_grid_style(BLACK.mix(0.08)).max_light_lines(4).draw()?;
        let titles = [
            ("north x (m)", (mid(&north), up.start, east.end + 0.25 * width(&east))),
            ("east y (m)", (north.end + 0.3 * width(&north), up.start, mid(&east))),
            ("up −z (m)", (north.start, up.end + 0.08 * width(&up), east.end)),
        ];
        chart.draw_series(
            titles.into_iter().map(|(text, at)| Text::new(text, at, (FONT, 16).into_font().color(&BLACK))),
        )?;
        for (i, track) in tracks.iter().enumerate() {
            let style = colour(mission, i).stroke_width(2);
            chart
                .draw_series(pieces(&track.iter().map(|s| point(s)).collect::<Vec<_>>(), style))?
                .label(label(mission, i))
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], style));
            if let (Some(first), Some(last)) = (track.first(), track.last()) {
                chart.draw_series([Circle::new(point(first), 4, style)])?;
                chart.draw_series([TriangleMarker::new(point(last), 7, style.filled())])?;
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT, 15))
            .draw()?;
        Ok(())
    })
}

/// Fig. 6: the formation centre minus the leader, per axis, and the formation error.
fn centre_error(path: &Path, mission: &Mission, result: &RunResult) -> anyhow::Result<()> {
    let n = mission.vehicle_count();
    let offsets: Vec<_> = mission.vehicles.iter().map(|v| v.offset_m).collect();
    let mut axes: Vec<Line> = [("x (north)", PALETTE[1]), ("y (east)", PALETTE[2]), ("z (down)", PALETTE[0])]
        .into_iter()
        .map(|(label, colour)| Line { label: label.to_string(), colour, points: Vec::new() })
        .collect();
    for at_t in result.samples.chunk_by(|a, b| a.t_s == b.t_s) {
        let mut positions = vec![None; n];
        for s in at_t {
            if let Some(p) = positions.get_mut(s.index) {
                *p = Some(s.state.position_m);
            }
        }
        // A time without every vehicle cannot give a centre.
        let Some(positions) = positions.into_iter().collect::<Option<Vec<_>>>() else {
            continue;
        };
        let d = formation_centroid(&positions, &offsets) - positions[mission.leader];
        for (k, line) in axes.iter_mut().enumerate() {
            line.points.push((at_t[0].t_s, d[k]));
        }
    }

    // Log scale: the floor is the smallest positive error, but no lower than rounding noise
    // (1e-16 of the largest); zeros (a perfect formation) sit on the floor.
    let errors = result.ticks.iter().map(|m| m.formation_error_m);
    let hi = errors.clone().fold(0.0, f64::max).max(1e-12);
    let floor = errors.filter(|&e| e > 0.0).fold(hi, f64::min).max(hi * 1e-16).min(hi / 10.0);
    let error = [Line {
        label: "largest follower formation error".to_string(),
        colour: BLACK,
        points: result.ticks.iter().map(|m| (m.t_s, m.formation_error_m.max(floor))).collect(),
    }];

    let title = format!("Fig. 6 — formation centre minus leader (mission \"{}\")", mission.name);
    render(path, &title, |area| {
        let panels = area.split_evenly((2, 1));
        time_panel(&panels[0], "centre − leader (m, NED)", span(&axes), None, &axes)?;
        time_panel(
            &panels[1],
            "formation error (m)",
            (floor / 2.0..hi * 2.0).log_scale(),
            Some(&|v| format!("{v:.0e}")),
            &error,
        )
    })
}

/// Create the PNG at `path`, white with `title` on top, and let `body` draw below the title.
fn render(path: &Path, title: &str, body: impl FnOnce(&Area<'_>) -> Plot) -> anyhow::Result<()> {
    let drawn = (|| -> Plot {
        let root = BitMapBackend::new(path, SIZE).into_drawing_area();
        root.fill(&WHITE)?;
        let area = root.titled(title, (FONT, 24))?;
        body(&area)?;
        root.present()?;
        Ok(())
    })();
    drawn.map_err(|e| anyhow!("cannot draw {}: {e}", path.display()))
}

/// A panel of `lines` against time, with a y axis described by `y_desc` over `y_range`
/// (tick labels by `y_format` if given).
fn time_panel<Y>(
    area: &Area<'_>,
    y_desc: &str,
    y_range: Y,
    y_format: Option<&dyn Fn(&f64) -> String>,
    lines: &[Line],
) -> Plot
where
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let t_end = lines.iter().flat_map(|l| l.points.last()).map(|p| p.0).fold(0.0, f64::max);
    let t_range = 0.0..if t_end > 0.0 { t_end } else { 1.0 };
    let mut chart = ChartBuilder::on(area)
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(75)
        .build_cartesian_2d(t_range, y_range)?;
    let mut mesh = chart.configure_mesh();
    mesh.x_desc("t (s)")
        .y_desc(y_desc)
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .light_line_style(BLACK.mix(0.04));
    if let Some(format) = y_format {
        mesh.y_label_formatter(format);
    }
    mesh.draw()?;
    for line in lines {
        let style = line.colour.stroke_width(2);
        chart
            .draw_series(pieces(&line.points, style))?
            .label(&line.label)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], style));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FONT, 14))
        .draw()?;
    Ok(())
}

/// A thick polyline as short pieces. plotters fills a thick path as one even-odd polygon,
/// so a path that crosses itself (a circle flown several times) would come out with holes.
fn pieces<P: Copy>(points: &[P], style: ShapeStyle) -> impl Iterator<Item = PathElement<P>> + '_ {
    const PIECE: usize = 16;
    (0..points.len().saturating_sub(1))
        .step_by(PIECE)
        .map(move |i| PathElement::new(points[i..(i + PIECE + 1).min(points.len())].to_vec(), style))
}

/// The y range that shows every point of `lines`, with a margin.
fn span(lines: &[Line]) -> Range<f64> {
    padded(lines.iter().flat_map(|l| &l.points).map(|p| p.1))
}

/// `min..max` of the finite `values`, widened by 5 % each side (and never empty).
fn padded(values: impl Iterator<Item = f64>) -> Range<f64> {
    let (lo, hi) =
        values.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if lo > hi {
        return -1.0..1.0;
    }
    let pad = if hi - lo > 1e-9 { 0.05 * (hi - lo) } else { 0.5_f64.max(0.1 * lo.abs()) };
    lo - pad..hi + pad
}

fn mid(r: &Range<f64>) -> f64 {
    0.5 * (r.start + r.end)
}

fn width(r: &Range<f64>) -> f64 {
    r.end - r.start
}

/// Register a system font once per process; the error says where it looked.
fn ensure_font() -> anyhow::Result<()> {
    static FONT_FOUND: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    match FONT_FOUND.get_or_init(|| register_system_font(Path::new(PREFERRED_FONT), Path::new(FONT_DIR))) {
        Ok(_) => Ok(()),
        Err(message) => Err(anyhow!("{message}")),
    }
}

/// Register `preferred`, or else the first usable *.ttf under `dir`, as the sans-serif font.
fn register_system_font(preferred: &Path, dir: &Path) -> Result<PathBuf, String> {
    let mut candidates = vec![preferred.to_path_buf()];
    find_ttf(dir, &mut candidates);
    for candidate in &candidates {
        let Ok(bytes) = std::fs::read(candidate) else {
            continue;
        };
        // plotters keeps the font for the rest of the process; this runs once.
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        if register_font(FONT, FontStyle::Normal, bytes).is_ok() {
            return Ok(candidate.clone());
        }
    }
    Err(format!(
        "no usable TrueType font for the figures: tried {} and every *.ttf under {} ({} found); `apt-get install fonts-dejavu-core` provides one",
        preferred.display(),
        dir.display(),
        candidates.len() - 1
    ))
}

/// Append every *.ttf under `dir` (recursively, in name order) to `out`; unreadable
/// directories are skipped.
fn find_ttf(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut paths: Vec<PathBuf> = entries.flatten().map(|e| e.path()).collect();
    paths.sort();
    for path in paths {
        if path.is_dir() {
            find_ttf(&path, out);
        } else if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("ttf")) {
            out.push(path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PNG_MAGIC: [u8; 8] = [0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];

    #[test]
    fn a_short_paper_run_gives_five_png_figures() -> anyhow::Result<()> {
        let mission_file = Path::new(env!("CARGO_MANIFEST_DIR")).join("mission/paper.toml");
        let mut mission = Mission::load(&mission_file)?;
        mission.duration_s = 0.2;
        let result = crate::lockstep::run(&mission, Default::default(), &mut |_| {});
        let dir = std::env::temp_dir().join(format!("quadform-plot-test-{}", std::process::id()));
        let files = match draw(&dir, &mission, &result) {
            Ok(files) => files,
            Err(e) if e.to_string().contains(PREFERRED_FONT) && e.to_string().contains(FONT_DIR) => {
                eprintln!("no system font, so only the error was checked: {e}");
                return Ok(());
            }
            Err(e) => return Err(e),
        };
        assert_eq!(files.len(), 5, "{files:?}");
        for file in &files {
            let bytes = std::fs::read(file).with_context(|| format!("reading {}", file.display()))?;
            assert!(bytes.starts_with(&PNG_MAGIC), "{} is not a PNG", file.display());
            assert!(bytes.len() > 5_000, "{} is only {} bytes", file.display(), bytes.len());
        }
        std::fs::remove_dir_all(&dir).with_context(|| format!("removing {}", dir.display()))
    }

    #[test]
    fn a_missing_font_is_an_error_naming_where_it_looked() {
        let Err(err) = register_system_font(Path::new("/nonexistent/Font.ttf"), Path::new("/nonexistent/fonts")) else {
            panic!("a font was registered from paths that do not exist");
        };
        assert!(err.contains("/nonexistent/Font.ttf") && err.contains("/nonexistent/fonts"), "{err}");
        assert!(err.contains("fonts-dejavu-core"), "{err}");
    }
}
