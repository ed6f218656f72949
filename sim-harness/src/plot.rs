//! Top-down PNG of an evaluation: walls, every episode's path, starts and goals.

use std::path::Path;

use plotters::prelude::*;

use crate::eval::Report;
use crate::maze::Maze;

/// Pixels per world unit.
const SCALE: f64 = 16.0;

/// One colour per task.
const TASK_COLOURS: [RGBColor; 5] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
];

/// Plotting failure.
#[derive(Debug, thiserror::Error)]
#[error("plot {path}: {msg}")]
pub struct PlotError {
    path: String,
    msg: String,
}

/// Draws the maze and the report's episode paths (kept with `keep_paths`) into a PNG.
/// Paths are lines in the task's colour; starts are small filled circles; goals are circles of
/// the success radius, filled when that episode succeeded; a cross marks where a failed episode
/// ended.
pub fn plot_report(
    path: &Path,
    maze: &Maze,
    report: &Report,
    goal_radius: f64,
) -> Result<(), PlotError> {
    let (x0, x1, y0, y1) = maze.bounds();
    let w = ((x1 - x0) * SCALE).round() as u32;
    let h = ((y1 - y0) * SCALE).round() as u32;
    crate::png::write_png(path, (w, h), |root| {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let mut chart = ChartBuilder::on(root)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| e.to_string())?;
        let wall = RGBColor(90, 90, 90);
        chart
            .draw_series(maze.walls().into_iter().map(|wl| {
                let (cx, cy, hx, hy) = (wl.pos[0], wl.pos[1], wl.half_size[0], wl.half_size[1]);
                Rectangle::new([(cx - hx, cy - hy), (cx + hx, cy + hy)], wall.filled())
            }))
            .map_err(|e| e.to_string())?;
        let r_px = (goal_radius * SCALE).round() as i32;
        for (k, task) in report.tasks.iter().enumerate() {
            let colour = TASK_COLOURS[k % TASK_COLOURS.len()];
            for ep in &task.episodes {
                // Only envs with a planar position are plotted.
                let (Some(start), Some(goal), Some(end)) = (ep.start, ep.goal, ep.end) else {
                    continue;
                };
                if ep.path.len() > 1 {
                    chart
                        .draw_series(LineSeries::new(
                            ep.path.iter().map(|p| (p[0], p[1])),
                            colour.mix(0.6).stroke_width(1),
                        ))
                        .map_err(|e| e.to_string())?;
                }
                chart
                    .draw_series(std::iter::once(Circle::new(
                        (start[0], start[1]),
                        3,
                        colour.filled(),
                    )))
                    .map_err(|e| e.to_string())?;
                let style = if ep.success {
                    colour.mix(0.5).filled()
                } else {
                    colour.stroke_width(2)
                };
                if !ep.success {
                    // Where a failed episode ended.
                    chart
                        .draw_series(std::iter::once(Cross::new(
                            (end[0], end[1]),
                            5,
                            colour.stroke_width(2),
                        )))
                        .map_err(|e| e.to_string())?;
                }
                chart
                    .draw_series(std::iter::once(Circle::new(
                        (goal[0], goal[1]),
                        r_px,
                        style,
                    )))
                    .map_err(|e| e.to_string())?;
            }
        }
        Ok(())
    })
    .map_err(|msg| PlotError {
        path: path.display().to_string(),
        msg,
    })
}
