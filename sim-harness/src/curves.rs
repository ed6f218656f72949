//! Training curves as PNG: success rate against gradient steps (from evaluations of a run's
//! intermediate checkpoints) next to the training and validation losses the trainer logged.
//!
//! Inputs are the two files a run folder holds (`scripts/results.sh --eval-every`):
//! - `metrics.jsonl`, the trainer's log: one JSON object per line with `step` and loss terms.
//!   Only `step`, `value/loss`, `val/value/loss` and the actor loss (`low_actor/loss` for the
//!   hierarchical agents, `actor/loss` for GCIVL) are read; other keys are ignored, lines that
//!   are not JSON objects are errors that name the line. A resumed run logs again the steps
//!   after its last checkpoint: the last line for a step wins.
//! - `curve/stepN.eval.json`, `sim-harness --json` reports of the checkpoint at step N, and the
//!   run's final report (its step: the last logged step).
//!
//! Everything is drawn in pixel coordinates through [`CurvesLayout`], so tests can find the pixel
//! of a (step, value) point. Loss panels use a log10 axis (losses span decades).

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::valueplot::draw_text;

/// Line colours, one per run in order (matplotlib's tab10).
pub const RUN_COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// The panels, left to right.
pub const PANELS: [&str; 4] = [
    "success rate",
    "value loss (train)",
    "value loss (val)",
    "actor loss (train)",
];

/// Failure to read a run or to draw.
#[derive(Debug, thiserror::Error)]
pub enum CurvesError {
    /// A file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A file's content is not what was expected.
    #[error("{path}: {msg}")]
    Parse {
        /// The file (and line).
        path: String,
        /// What was expected and what was found.
        msg: String,
    },
    /// Nothing to draw, or inconsistent arguments.
    #[error("{0}")]
    Input(String),
    /// Drawing or writing the PNG failed.
    #[error("plot {path}: {msg}")]
    Draw {
        /// The PNG.
        path: String,
        /// The backend's message.
        msg: String,
    },
}

/// One run's curves, each a list of `(step, value)` sorted by step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunCurves {
    /// Legend label (e.g. the agent).
    pub label: String,
    /// Success rate in 0..1 at evaluated checkpoints.
    pub success: Vec<(f64, f64)>,
    /// `value/loss`.
    pub value_loss: Vec<(f64, f64)>,
    /// `val/value/loss`.
    pub val_value_loss: Vec<(f64, f64)>,
    /// `low_actor/loss`, else `actor/loss`.
    pub actor_loss: Vec<(f64, f64)>,
}

impl RunCurves {
    /// The curve drawn in panel `k` of [`PANELS`].
    pub fn panel(&self, k: usize) -> &[(f64, f64)] {
        match k {
            0 => &self.success,
            1 => &self.value_loss,
            2 => &self.val_value_loss,
            _ => &self.actor_loss,
        }
    }

    /// Reads a run folder: `metrics.jsonl`, every `curve/stepN.eval.json`, and `final_eval` (a
    /// report of the run's last checkpoint) when given.
    pub fn read(label: &str, dir: &Path, final_eval: Option<&Path>) -> Result<Self, CurvesError> {
        let metrics = dir.join("metrics.jsonl");
        let text = read(&metrics)?;
        let mut rows: Vec<(u64, serde_json::Value)> = Vec::new();
        for (n, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let at = || format!("{} line {}", metrics.display(), n + 1);
            let v: serde_json::Value =
                serde_json::from_str(line).map_err(|e| CurvesError::Parse {
                    path: at(),
                    msg: format!("expected a JSON object, found invalid JSON ({e})"),
                })?;
            let step =
                v.get("step")
                    .and_then(|s| s.as_u64())
                    .ok_or_else(|| CurvesError::Parse {
                        path: at(),
                        msg: "expected an unsigned integer `step`, found none".into(),
                    })?;
            rows.push((step, v));
        }
        // A resumed run logs the steps after its last checkpoint again: the later line wins.
        rows.reverse();
        rows.sort_by_key(|r| r.0); // stable: among equal steps the later line comes first
        rows.dedup_by_key(|r| r.0);
        let series = |key: &str| -> Vec<(f64, f64)> {
            rows.iter()
                .filter_map(|(s, v)| v.get(key)?.as_f64().map(|x| (*s as f64, x)))
                .filter(|(_, x)| x.is_finite())
                .collect()
        };
        let mut actor_loss = series("low_actor/loss");
        if actor_loss.is_empty() {
            actor_loss = series("actor/loss");
        }
        let mut success = Vec::new();
        let curve_dir = dir.join("curve");
        if curve_dir.is_dir() {
            let entries = std::fs::read_dir(&curve_dir).map_err(|e| io(&curve_dir, e))?;
            for e in entries {
                let p = e.map_err(|e| io(&curve_dir, e))?.path();
                let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
                let Some(step) = name
                    .strip_prefix("step")
                    .and_then(|s| s.strip_suffix(".eval.json"))
                else {
                    continue;
                };
                let step: u64 = step.parse().map_err(|_| CurvesError::Parse {
                    path: p.display().to_string(),
                    msg: format!("expected a file name stepN.eval.json, found {name}"),
                })?;
                success.push((step as f64, success_rate(&p)?));
            }
        }
        if let Some(f) = final_eval {
            let last = rows.last().map(|r| r.0).ok_or_else(|| CurvesError::Parse {
                path: metrics.display().to_string(),
                msg: "expected at least one logged step for the final evaluation, found none"
                    .into(),
            })?;
            success.retain(|p| p.0 != last as f64);
            success.push((last as f64, success_rate(f)?));
        }
        success.sort_by(|a, b| a.0.total_cmp(&b.0));
        Ok(Self {
            label: label.to_string(),
            success,
            value_loss: series("value/loss"),
            val_value_loss: series("val/value/loss"),
            actor_loss,
        })
    }
}

fn io(path: &Path, source: std::io::Error) -> CurvesError {
    CurvesError::Io {
        path: path.display().to_string(),
        source,
    }
}

fn read(path: &Path) -> Result<String, CurvesError> {
    std::fs::read_to_string(path).map_err(|e| io(path, e))
}

/// `success_rate` (0..1) of a `sim-harness --json` report.
fn success_rate(path: &Path) -> Result<f64, CurvesError> {
    let v: serde_json::Value =
        serde_json::from_str(&read(path)?).map_err(|e| CurvesError::Parse {
            path: path.display().to_string(),
            msg: format!("expected a sim-harness --json report, found invalid JSON ({e})"),
        })?;
    v.get("success_rate")
        .and_then(|s| s.as_f64())
        .filter(|s| (0.0..=1.0).contains(s))
        .ok_or_else(|| CurvesError::Parse {
            path: path.display().to_string(),
            msg: format!(
                "expected `success_rate` in 0..1, found {}",
                v.get("success_rate")
                    .map_or("none".to_string(), |s| s.to_string())
            ),
        })
}

/// Pixel geometry of the figure: a title strip, then the panels side by side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvesLayout {
    /// Largest step on the shared x axis.
    pub max_step: f64,
    /// Per panel: (low, high) of the y axis; log10 of the values for the loss panels.
    pub y_range: [(f64, f64); 4],
}

/// Height of the figure title strip.
pub const TITLE_H: i32 = 26;
/// Size of one panel (plot box plus its labels).
pub const PANEL: (i32, i32) = (380, 280);
/// Offsets of the plot box inside a panel: left (y labels), top (title), right, bottom (x labels).
pub const BOX: (i32, i32, i32, i32) = (64, 22, 12, 44);

impl CurvesLayout {
    /// Axes that hold every run's points: x from 0 to the largest step, success 0..1, each loss
    /// panel from its smallest to largest positive value (log10, widened to whole decades).
    pub fn new(runs: &[RunCurves]) -> Self {
        let max_step = runs
            .iter()
            .flat_map(|r| (0..4).flat_map(move |k| r.panel(k).iter().map(|p| p.0)))
            .fold(0.0f64, f64::max)
            .max(1.0);
        let mut y_range = [(0.0, 1.0); 4];
        for (k, range) in y_range.iter_mut().enumerate().skip(1) {
            let logs = runs
                .iter()
                .flat_map(|r| r.panel(k).iter())
                .filter(|p| p.1 > 0.0)
                .map(|p| p.1.log10());
            let (lo, hi) = logs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                (a.min(x), b.max(x))
            });
            *range = if lo.is_finite() {
                (lo.floor(), hi.ceil().max(lo.floor() + 1.0))
            } else {
                (-1.0, 0.0)
            };
        }
        Self { max_step, y_range }
    }

    /// Size of the PNG.
    pub fn canvas(&self) -> (u32, u32) {
        ((PANEL.0 * 4) as u32, (TITLE_H + PANEL.1) as u32)
    }

    /// Plot box of panel `k`: top-left and bottom-right pixels.
    pub fn plot_box(&self, k: usize) -> ((i32, i32), (i32, i32)) {
        let x0 = k as i32 * PANEL.0 + BOX.0;
        let y0 = TITLE_H + BOX.1;
        (
            (x0, y0),
            (
                k as i32 * PANEL.0 + PANEL.0 - BOX.2,
                TITLE_H + PANEL.1 - BOX.3,
            ),
        )
    }

    /// Pixel of `(step, value)` in panel `k` (`None` for a non-positive loss on a log axis).
    pub fn to_pixel(&self, k: usize, (step, value): (f64, f64)) -> Option<(i32, i32)> {
        let y = if k == 0 {
            value
        } else if value > 0.0 {
            value.log10()
        } else {
            return None;
        };
        let ((x0, y0), (x1, y1)) = self.plot_box(k);
        let (lo, hi) = self.y_range[k];
        let fx = step / self.max_step;
        let fy = (y - lo) / (hi - lo);
        Some((
            x0 + (fx * (x1 - x0) as f64).round() as i32,
            y1 - (fy * (y1 - y0) as f64).round() as i32,
        ))
    }
}

/// A step count as a short label (12000 -> "12k").
fn format_step(s: f64) -> String {
    if s >= 1e6 {
        format!("{}M", s / 1e6)
    } else if s >= 1e3 {
        format!("{}k", s / 1e3)
    } else {
        format!("{s}")
    }
}

/// 10^d as a short label: "0.01", "1", "100", "1e-5".
fn format_decade(d: i32) -> String {
    match d {
        -3..=-1 => format!("{:.*}", (-d) as usize, 10f64.powi(d)),
        0..=3 => format!("{}", 10i32.pow(d as u32)),
        _ => format!("1e{d}"),
    }
}

/// Draws the figure onto `root` (sized [`CurvesLayout::canvas`]).
pub fn render_curves<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    runs: &[RunCurves],
) -> Result<(), String> {
    let layout = CurvesLayout::new(runs);
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    draw_text(root, title, (8, 6), 2, BLACK)?;
    let grey = RGBColor(200, 200, 200);
    for (k, name) in PANELS.iter().enumerate() {
        let ((x0, y0), (x1, y1)) = layout.plot_box(k);
        draw_text(root, name, (x0, y0 - 14), 1, BLACK)?;
        // Grid and tick labels: 5 x ticks; y ticks at 0, 0.25, .. 1 or at each decade.
        for t in 0..=4 {
            let s = layout.max_step * t as f64 / 4.0;
            let (px, _) = layout.to_pixel(k, (s, 1.0)).unwrap_or((x0, y0));
            root.draw(&PathElement::new([(px, y0), (px, y1)], grey))
                .map_err(e)?;
            let label = format_step(s);
            draw_text(
                root,
                &label,
                (px - 4 * label.len() as i32, y1 + 6),
                1,
                BLACK,
            )?;
        }
        let y_ticks: Vec<(f64, String)> = if k == 0 {
            (0..=4)
                .map(|t| (t as f64 / 4.0, format!("{}%", t * 25)))
                .collect()
        } else {
            let (lo, hi) = layout.y_range[k];
            (lo as i32..=hi as i32)
                .map(|d| (10f64.powi(d), format_decade(d)))
                .collect()
        };
        for (v, label) in y_ticks {
            if let Some((_, py)) = layout.to_pixel(k, (0.0, v)) {
                root.draw(&PathElement::new([(x0, py), (x1, py)], grey))
                    .map_err(e)?;
                draw_text(
                    root,
                    &label,
                    (x0 - 6 - 8 * label.len() as i32, py - 4),
                    1,
                    BLACK,
                )?;
            }
        }
        root.draw(&Rectangle::new([(x0, y0), (x1, y1)], BLACK.stroke_width(1)))
            .map_err(e)?;
        draw_text(
            root,
            "gradient steps",
            (x0 + (x1 - x0) / 2 - 56, y1 + 24),
            1,
            BLACK,
        )?;
        for (r, run) in runs.iter().enumerate() {
            let colour = RUN_COLOURS[r % RUN_COLOURS.len()];
            let pts: Vec<(i32, i32)> = run
                .panel(k)
                .iter()
                .filter_map(|&p| layout.to_pixel(k, p))
                .collect();
            if pts.len() > 1 {
                root.draw(&PathElement::new(pts.clone(), colour.stroke_width(2)))
                    .map_err(e)?;
            }
            if k == 0 {
                for &p in &pts {
                    root.draw(&Circle::new(p, 3, colour.filled())).map_err(e)?;
                }
            }
        }
    }
    // Legend, in the title strip right of the title.
    let mut lx = 8 + 16 * title.chars().count() as i32 + 24;
    for (r, run) in runs.iter().enumerate() {
        let colour = RUN_COLOURS[r % RUN_COLOURS.len()];
        root.draw(&Rectangle::new([(lx, 9), (lx + 20, 17)], colour.filled()))
            .map_err(e)?;
        draw_text(root, &run.label, (lx + 26, 9), 1, BLACK)?;
        lx += 26 + 8 * run.label.chars().count() as i32 + 20;
    }
    Ok(())
}

/// One `--run LABEL=DIR` argument.
#[derive(Debug, Clone, PartialEq)]
pub struct RunArg {
    /// Legend label.
    pub label: String,
    /// Run folder.
    pub dir: PathBuf,
}

impl std::str::FromStr for RunArg {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.split_once('=') {
            Some((l, d)) if !l.is_empty() && !d.is_empty() => Ok(Self {
                label: l.to_string(),
                dir: PathBuf::from(d),
            }),
            _ => Err(format!("expected LABEL=RUN_DIR, found '{s}'")),
        }
    }
}

/// Writes the figure of `runs` to `path`.
pub fn plot_curves(path: &Path, title: &str, runs: &[RunCurves]) -> Result<(), CurvesError> {
    if runs.is_empty() {
        return Err(CurvesError::Input(
            "no runs to plot: pass at least one --run".into(),
        ));
    }
    let err = |msg: String| CurvesError::Draw {
        path: path.display().to_string(),
        msg,
    };
    crate::png::write_png(path, CurvesLayout::new(runs).canvas(), |root| {
        render_curves(root, title, runs)
    })
    .map_err(err)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decade_labels() {
        let l: Vec<String> = (-4..=4).map(format_decade).collect();
        assert_eq!(
            l,
            [
                "1e-4", "0.001", "0.01", "0.1", "1", "10", "100", "1000", "1e4"
            ]
        );
        assert_eq!(format_step(6250.0), "6.25k");
        assert_eq!(format_step(2e6), "2M");
        assert_eq!(format_step(500.0), "500");
    }
}
