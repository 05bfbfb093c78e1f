//! The HTML reports people look at: the calibration's (`calibrate --report`) and the
//! reconstruction's (`reconstruct --report`). One self-contained page each, plots as inline
//! SVG (no script or network needed to read them), every text from a file escaped.
//!
//! Each page ends with a small script that checks its own plots and writes the result into
//! `<body data-plots=N data-empty-plots=M>`: the report test opens the page in headless
//! Chromium and reads it back, with the console, to know the page rendered.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use nalgebra::Vector2;
use primas_calib::{Camera, Vec3};

use crate::tracks::Trajectories;

/// Text for HTML: `&`, `<`, `>` and quotes escaped.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// A whole page: the shared style, `body`, and the self-check.
fn page(title: &str, body: &str) -> String {
    format!(
        "<!doctype html><html lang=en><meta charset=utf-8><title>{}</title>\
         <style>body{{font-family:sans-serif;margin:2em;max-width:1100px}}\
         svg{{background:#fafafa;border:1px solid #ddd;margin:4px;vertical-align:top}}\
         td,th{{padding:2px 8px;text-align:right}}th{{background:#eee}}td:first-child,th:first-child{{text-align:left}}\
         .note{{color:#555}}</style><body>{body}\
         <script>\
         const plots=[...document.querySelectorAll('svg')];\
         const empty=plots.filter(s=>{{const b=s.getBBox();return s.childElementCount===0||b.width===0||b.height===0;}});\
         document.body.dataset.plots=plots.length;document.body.dataset.emptyPlots=empty.length;\
         </script></html>",
        escape(title)
    )
}

/// Writes `index.html` into `dir` (created).
fn write_page(dir: &Path, html: &str) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = dir.join("index.html");
    std::fs::write(&path, html).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// The calibration's figures a report shows.
#[derive(Debug)]
pub struct CalibrationPage<'a> {
    pub title: String,
    /// The summary paragraph (escaped by the caller where it holds file names).
    pub summary: String,
    pub notes: &'a [String],
    pub cameras: &'a [Camera],
    pub rms_px: &'a [f64],
    /// Per camera: the observed pixels and their residuals (observed − projected).
    pub observed: &'a [Vec<Vector2<f64>>],
    pub residuals: &'a [Vec<Vector2<f64>>],
    /// World points the calibration placed (plate markers, wand markers).
    pub points: &'a [Vec3],
}

/// The calibration report: per camera the residual scatter and where in the image the
/// observations lie (the share of an 8 × 8 grid of the image they reach), and the cameras
/// around the calibrated points.
pub fn calibration_report(dir: &Path, p: &CalibrationPage<'_>) -> Result<PathBuf> {
    let mut body = format!("<h1>{}</h1><p>{}</p><ul>", escape(&p.title), p.summary);
    for n in p.notes {
        let _ = write!(body, "<li>{}</li>", escape(n));
    }
    body.push_str(
        "</ul><h2>Per camera</h2><table><tr><th>camera</th><th>RMS px</th><th>observations</th><th>image covered</th></tr>",
    );
    for (c, cam) in p.cameras.iter().enumerate() {
        let _ = write!(
            body,
            "<tr><td>{}</td><td>{:.3}</td><td>{}</td><td>{:.0} %</td></tr>",
            escape(&cam.name),
            p.rms_px.get(c).copied().unwrap_or(f64::NAN),
            p.residuals.get(c).map_or(0, Vec::len),
            100.0 * coverage(cam, p.observed.get(c).map_or(&[][..], Vec::as_slice))
        );
    }
    body.push_str("</table><h2>Residuals (x right, y down; circle = 3 × RMS)</h2>");
    for (c, cam) in p.cameras.iter().enumerate() {
        let res = p.residuals.get(c).map_or(&[][..], Vec::as_slice);
        body.push_str(&residual_plot(&cam.name, res, p.rms_px.get(c).copied().unwrap_or(0.0)));
    }
    body.push_str(
        "<h2>Where the observations are in each image</h2><p class=note>Points near the image's edges and \
         corners fix the distortion; an empty region is one the calibration knows little about.</p>",
    );
    for (c, cam) in p.cameras.iter().enumerate() {
        body.push_str(&coverage_plot(cam, p.observed.get(c).map_or(&[][..], Vec::as_slice)));
    }
    body.push_str("<h2>Camera layout (top view, world x right, y up)</h2>");
    body.push_str(&layout_plot(p.cameras, p.points, Projection::Top));
    write_page(dir, &page(&p.title, &body))
}

/// Share of the cells of an 8 × 8 grid over the image that hold an observation.
fn coverage(camera: &Camera, pixels: &[Vector2<f64>]) -> f64 {
    let mut cells = [false; 64];
    let (w, h) = (f64::from(camera.width.max(1)), f64::from(camera.height.max(1)));
    for p in pixels {
        if p.x >= 0.0 && p.y >= 0.0 && p.x < w && p.y < h {
            cells[(p.y / h * 8.0) as usize * 8 + (p.x / w * 8.0) as usize] = true;
        }
    }
    cells.iter().filter(|c| **c).count() as f64 / 64.0
}

fn residual_plot(name: &str, residuals: &[Vector2<f64>], rms: f64) -> String {
    let size = 220.0;
    let scale_px = residuals.iter().map(|r| r.x.abs().max(r.y.abs())).fold(3.0 * rms, f64::max).max(1e-6) * 1.1;
    let to = |v: f64| size / 2.0 + v / scale_px * size / 2.0;
    let mut svg = format!(
        "<svg width={size} height={size} viewBox='0 0 {size} {size}'><text x=4 y=14 font-size=12>{}: ±{scale_px:.2} px</text>\
         <line x1=0 y1={h} x2={size} y2={h} stroke=#ccc /><line x1={h} y1=0 x2={h} y2={size} stroke=#ccc />\
         <circle cx={h} cy={h} r={r:.1} fill=none stroke=#c33 />",
        escape(name),
        h = size / 2.0,
        r = 3.0 * rms / scale_px * size / 2.0
    );
    // At most 4000 dots per camera keeps the page light.
    let step = residuals.len().div_ceil(4000).max(1);
    for r in residuals.iter().step_by(step) {
        let _ = write!(svg, "<circle cx={:.1} cy={:.1} r=1 fill=#36c fill-opacity=0.4 />", to(r.x), to(r.y));
    }
    svg.push_str("</svg>");
    svg
}

fn coverage_plot(camera: &Camera, pixels: &[Vector2<f64>]) -> String {
    let (w, h) = (f64::from(camera.width.max(1)), f64::from(camera.height.max(1)));
    let scale = 260.0 / w.max(h);
    let (sw, sh) = (w * scale, h * scale);
    let mut svg = format!(
        "<svg width={sw:.0} height={:.0} viewBox='0 0 {sw:.1} {:.1}'><rect x=0 y=16 width={sw:.1} height={sh:.1} \
         fill=#fff stroke=#999 /><text x=4 y=12 font-size=12>{}: {} × {} px, {:.0} % covered</text>",
        sh + 16.0,
        sh + 16.0,
        escape(&camera.name),
        camera.width,
        camera.height,
        100.0 * coverage(camera, pixels)
    );
    let step = pixels.len().div_ceil(4000).max(1);
    for p in pixels.iter().step_by(step) {
        let _ =
            write!(svg, "<circle cx={:.1} cy={:.1} r=1 fill=#393 fill-opacity=0.5 />", p.x * scale, 16.0 + p.y * scale);
    }
    svg.push_str("</svg>");
    svg
}

/// Which world plane a layout plot shows.
#[derive(Clone, Copy)]
enum Projection {
    /// x right, y up.
    Top,
    /// x right, z up.
    Front,
}

impl Projection {
    fn of(self, p: &Vec3) -> Vector2<f64> {
        match self {
            Projection::Top => p.xy(),
            Projection::Front => Vector2::new(p.x, p.z),
        }
    }
}

/// Cameras (red, with their viewing direction) around grey points, in one world plane.
fn layout_plot(cameras: &[Camera], points: &[Vec3], projection: Projection) -> String {
    let size = 420.0;
    let mut all: Vec<Vector2<f64>> = cameras.iter().map(|c| projection.of(&c.exterior.centre())).collect();
    all.extend(points.iter().map(|p| projection.of(p)));
    let (mut lo, mut hi) = (Vector2::repeat(f64::INFINITY), Vector2::repeat(f64::NEG_INFINITY));
    for p in all.iter().filter(|p| p.x.is_finite() && p.y.is_finite()) {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    if !(lo.x.is_finite() && hi.x.is_finite()) {
        (lo, hi) = (Vector2::zeros(), Vector2::repeat(1.0));
    }
    let span = (hi - lo).max().max(1e-6) * 1.15;
    let mid = (lo + hi) / 2.0;
    let to = |p: Vector2<f64>| ((p.x - mid.x) / span * size + size / 2.0, size / 2.0 - (p.y - mid.y) / span * size);
    let mut svg = format!("<svg width={size} height={size} viewBox='0 0 {size} {size}'>");
    let step = points.len().div_ceil(4000).max(1);
    for p in points.iter().step_by(step) {
        let (x, y) = to(projection.of(p));
        let _ = write!(svg, "<circle cx={x:.1} cy={y:.1} r=1.2 fill=#999 fill-opacity=0.6 />");
    }
    for cam in cameras {
        let c = cam.exterior.centre();
        let axis = projection.of(&(cam.exterior.rotation.inverse() * Vec3::z()));
        let (x, y) = to(projection.of(&c));
        let tip = projection.of(&c) + axis.try_normalize(1e-12).unwrap_or_else(Vector2::zeros) * span * 0.08;
        let (x2, y2) = to(tip);
        // Names on the right half end at their camera, so that none runs off the plot.
        let (label_x, anchor) = if x > size / 2.0 { (x - 7.0, "end") } else { (x + 7.0, "start") };
        let _ = write!(
            svg,
            "<line x1={x:.1} y1={y:.1} x2={x2:.1} y2={y2:.1} stroke=#c33 stroke-width=2 />\
             <circle cx={x:.1} cy={y:.1} r=5 fill=#c33 /><text x={label_x:.1} y={:.1} font-size=12 \
             text-anchor={anchor}>{}</text>",
            y - 7.0,
            escape(&cam.name)
        );
    }
    svg.push_str("</svg>");
    svg
}

/// One column's figures in the reconstruction report.
struct ColumnSummary {
    name: String,
    labelled: bool,
    frames_seen: usize,
    first: usize,
    last: usize,
    gaps: usize,
    longest_gap: usize,
    median_rms_px: f64,
    p95_rms_px: f64,
}

fn summarise(t: &Trajectories, k: usize) -> Option<ColumnSummary> {
    let seen: Vec<usize> = (0..t.frames.len()).filter(|&r| t.positions[r][k].is_some()).collect();
    let (&first, &last) = (seen.first()?, seen.last()?);
    let (mut gaps, mut longest_gap) = (0, 0);
    for pair in seen.windows(2) {
        let missing = pair[1] - pair[0] - 1;
        if missing > 0 {
            gaps += 1;
            longest_gap = longest_gap.max(missing);
        }
    }
    let mut rms: Vec<f64> = (first..=last).filter_map(|r| t.rms_px[r][k]).filter(|v| v.is_finite()).collect();
    rms.sort_by(f64::total_cmp);
    let at = |q: f64| rms.get(((rms.len() as f64 - 1.0) * q).round() as usize).copied().unwrap_or(f64::NAN);
    Some(ColumnSummary {
        name: t.columns[k].clone(),
        labelled: t.labelled[k],
        frames_seen: seen.len(),
        first,
        last,
        gaps,
        longest_gap,
        median_rms_px: at(0.5),
        p95_rms_px: at(0.95),
    })
}

/// Rows of the per-marker table shown in full; the rest are summed up in one line.
const TABLE_ROWS: usize = 60;

/// The reconstruction report of a track file: per marker (or track) how long it was seen,
/// its gaps and its reprojection RMS; the track lengths; the points per frame; and the
/// volume the points fill, from above and from the front, with the cameras.
pub fn tracks_report(dir: &Path, source: &Path, t: &Trajectories, cameras: &[Camera]) -> Result<PathBuf> {
    let mut columns: Vec<ColumnSummary> = (0..t.columns.len()).filter_map(|k| summarise(t, k)).collect();
    // Named markers first (in the file's order), then tracks longest first.
    columns.sort_by(|a, b| {
        b.labelled.cmp(&a.labelled).then(if a.labelled {
            std::cmp::Ordering::Equal
        } else {
            b.frames_seen.cmp(&a.frames_seen)
        })
    });
    let frames = t.frames.len();
    let samples: usize = columns.iter().map(|c| c.frames_seen).sum();
    let named = columns.iter().filter(|c| c.labelled).count();
    let mut body = format!(
        "<h1>Reconstruction report</h1><p><code>{}</code>: {frames} frames at {:.1} Hz, {} trajectories ({named} named \
         markers, {} tracks), {samples} positions, {:.1} a frame.</p>",
        escape(&source.display().to_string()),
        t.rate_hz,
        columns.len(),
        columns.len() - named,
        samples as f64 / frames.max(1) as f64
    );
    body.push_str(
        "<h2>Per marker</h2><table><tr><th>marker / track</th><th>frames seen</th><th>first – last</th><th>gaps</th>\
         <th>longest gap</th><th>reprojection RMS px (median)</th><th>(95 %)</th></tr>",
    );
    for c in columns.iter().take(TABLE_ROWS) {
        let _ = write!(
            body,
            "<tr><td>{}</td><td>{}</td><td>{} – {}</td><td>{}</td><td>{}</td><td>{:.3}</td><td>{:.3}</td></tr>",
            escape(&c.name),
            c.frames_seen,
            c.first,
            c.last,
            c.gaps,
            c.longest_gap,
            c.median_rms_px,
            c.p95_rms_px
        );
    }
    if columns.len() > TABLE_ROWS {
        let rest = &columns[TABLE_ROWS..];
        let _ = write!(
            body,
            "<tr><td>{} more</td><td>{}</td><td></td><td>{}</td><td></td><td></td><td></td></tr>",
            rest.len(),
            rest.iter().map(|c| c.frames_seen).sum::<usize>(),
            rest.iter().map(|c| c.gaps).sum::<usize>()
        );
    }
    body.push_str("</table><h2>How long each trajectory was seen (frames)</h2>");
    body.push_str(&histogram(&columns.iter().map(|c| c.frames_seen as f64).collect::<Vec<_>>(), "frames seen"));
    body.push_str("<h2>Points per frame</h2>");
    let per_frame: Vec<f64> =
        (0..frames).map(|r| t.positions[r].iter().filter(|p| p.is_some()).count() as f64).collect();
    body.push_str(&series_plot(&per_frame, t.rate_hz));
    body.push_str(
        "<h2>The volume the points fill (left: from above, x right, y up; right: from the front, x right, z up)</h2>",
    );
    let points: Vec<Vec3> = t
        .positions
        .iter()
        .flatten()
        .flatten()
        .map(|p| Vec3::new(p[0], p[1], p[2]))
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .collect();
    body.push_str(&layout_plot(cameras, &points, Projection::Top));
    body.push_str(&layout_plot(cameras, &points, Projection::Front));
    write_page(dir, &page("primas reconstruction report", &body))
}

/// A histogram of `values` in 20 bins.
fn histogram(values: &[f64], label: &str) -> String {
    let (w, h) = (520.0, 200.0);
    let (lo, hi) = values.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(*v), b.max(*v)));
    let mut svg = format!("<svg width={w} height={h} viewBox='0 0 {w} {h}'>");
    if values.is_empty() {
        svg.push_str("<text x=10 y=20 font-size=12>no trajectories</text></svg>");
        return svg;
    }
    let bins = 20;
    let width = ((hi - lo) / bins as f64).max(1.0);
    let mut counts = vec![0usize; bins];
    for v in values {
        counts[(((v - lo) / width) as usize).min(bins - 1)] += 1;
    }
    let top = counts.iter().copied().max().unwrap_or(1).max(1) as f64;
    for (i, &n) in counts.iter().enumerate() {
        let bh = n as f64 / top * (h - 40.0);
        let x = 30.0 + i as f64 * (w - 40.0) / bins as f64;
        let _ = write!(
            svg,
            "<rect x={x:.1} y={:.1} width={:.1} height={bh:.1} fill=#36c><title>{} – {}: {n}</title></rect>",
            h - 20.0 - bh,
            (w - 40.0) / bins as f64 - 2.0,
            (lo + i as f64 * width).round(),
            (lo + (i + 1) as f64 * width).round()
        );
    }
    let _ = write!(
        svg,
        "<text x=30 y={:.0} font-size=11>{lo:.0}</text><text x={:.0} y={:.0} font-size=11 text-anchor=end>{hi:.0} {}</text>\
         <text x=4 y=14 font-size=11>{} at most</text></svg>",
        h - 6.0,
        w - 10.0,
        h - 6.0,
        escape(label),
        top
    );
    svg
}

/// A value per frame over time.
fn series_plot(values: &[f64], rate_hz: f64) -> String {
    let (w, h) = (520.0, 160.0);
    let top = values.iter().copied().fold(1.0f64, f64::max);
    let n = values.len().max(2);
    let step = n.div_ceil(1000).max(1);
    let mut path = String::new();
    for (i, v) in values.iter().enumerate().step_by(step) {
        let x = 30.0 + i as f64 / (n - 1) as f64 * (w - 40.0);
        let y = h - 20.0 - v / top * (h - 40.0);
        let _ = write!(path, "{}{x:.1},{y:.1} ", if path.is_empty() { "M" } else { "L" });
    }
    format!(
        "<svg width={w} height={h} viewBox='0 0 {w} {h}'><path d='{path}' fill=none stroke=#36c />\
         <text x=4 y=14 font-size=11>{top:.0} at most</text><text x={:.0} y={:.0} font-size=11 text-anchor=end>{:.1} s</text></svg>",
        w - 10.0,
        h - 6.0,
        values.len() as f64 / rate_hz.max(1e-9)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_from_files_is_escaped() {
        assert_eq!(escape("<b>a & 'b'</b>"), "&lt;b&gt;a &amp; &#39;b&#39;&lt;/b&gt;");
    }
}
