//! Value landscapes as PNG (the paper's Figure 2, left): one panel per value function, side by
//! side, each a top-down heat map of V(s, g) over the maze's free xy plane, walls drawn, the goal
//! a red star, a colour bar with the panel's min and max.
//!
//! Everything is drawn in pixel coordinates ([`Layout`]), so tests can find a world point's pixel.
//! Text uses the public-domain 8x8 bitmap font of `font8x8` (no system fonts needed).

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::maze::Maze;
use crate::values::GridLayout;

/// Pixels per world unit (as in [`crate::plot`]).
pub const SCALE: f64 = 16.0;
/// Height of the title strip above each map.
pub const TITLE_H: u32 = 28;
/// Margin around each map.
pub const MARGIN: u32 = 8;
/// Width of the colour-bar column right of each map (bar and labels).
pub const BAR_COLUMN: u32 = 96;
/// Width of the colour bar itself.
pub const BAR_W: u32 = 14;
/// Wall colour.
pub const WALL: RGBColor = RGBColor(60, 60, 60);
/// Background (outside the free cells and the walls).
pub const BACKGROUND: RGBColor = WHITE;
/// Goal marker colour.
pub const GOAL: RGBColor = RGBColor(230, 20, 20);

/// Viridis, sampled at 9 evenly spaced points (matplotlib's table); linear in between.
const VIRIDIS: [(u8, u8, u8); 9] = [
    (68, 1, 84),
    (71, 44, 122),
    (59, 81, 139),
    (44, 113, 142),
    (33, 144, 141),
    (39, 173, 129),
    (92, 200, 99),
    (170, 220, 50),
    (253, 231, 37),
];

/// Colour of `f` in 0..1 (clamped) on the viridis map: 0 dark purple (low V), 1 yellow (high V).
pub fn viridis(f: f64) -> RGBColor {
    let f = if f.is_finite() {
        f.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = f * (VIRIDIS.len() - 1) as f64;
    let k = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let t = x - k as f64;
    let (a, b) = (VIRIDIS[k], VIRIDIS[k + 1]);
    let mix = |p: u8, q: u8| (p as f64 + (q as f64 - p as f64) * t).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Plotting failure.
#[derive(Debug, thiserror::Error)]
pub enum ValuePlotError {
    /// The drawing backend failed.
    #[error("plot {path}: {msg}")]
    Draw {
        /// Output file.
        path: String,
        /// Cause.
        msg: String,
    },
    /// Inputs do not fit together.
    #[error("plot: {0}")]
    Input(String),
}

/// One panel: a label and one value per grid point.
#[derive(Clone, Copy, Debug)]
pub struct ValuePanel<'a> {
    /// Title drawn above the map (e.g. `LAVL`).
    pub label: &'a str,
    /// Values, one per `grid.xy` row.
    pub values: &'a [f64],
}

/// Pixel geometry of a figure with `panels` panels of one maze.
#[derive(Clone, Copy, Debug)]
pub struct Layout {
    /// Maze bounds `(x_min, x_max, y_min, y_max)`.
    pub bounds: (f64, f64, f64, f64),
    /// Number of panels.
    pub panels: usize,
}

impl Layout {
    /// Layout for `maze`.
    pub fn new(maze: &Maze, panels: usize) -> Self {
        Layout {
            bounds: maze.bounds(),
            panels,
        }
    }
    /// Map size in pixels.
    pub fn map_size(&self) -> (u32, u32) {
        let (x0, x1, y0, y1) = self.bounds;
        (
            ((x1 - x0) * SCALE).round() as u32,
            ((y1 - y0) * SCALE).round() as u32,
        )
    }
    /// Width of one panel.
    pub fn panel_width(&self) -> u32 {
        MARGIN + self.map_size().0 + BAR_COLUMN
    }
    /// Whole canvas.
    pub fn canvas(&self) -> (u32, u32) {
        (
            self.panels as u32 * self.panel_width(),
            TITLE_H + self.map_size().1 + MARGIN,
        )
    }
    /// Top-left pixel of panel `k`'s map.
    pub fn map_origin(&self, k: usize) -> (i32, i32) {
        (
            (k as u32 * self.panel_width() + MARGIN) as i32,
            TITLE_H as i32,
        )
    }
    /// Pixel of world point `xy` in panel `k` (x right, y up in the world; down in the image).
    pub fn to_pixel(&self, k: usize, xy: [f64; 2]) -> (i32, i32) {
        let (x0, _, _, y1) = self.bounds;
        let (ox, oy) = self.map_origin(k);
        (
            ox + ((xy[0] - x0) * SCALE).round() as i32,
            oy + ((y1 - xy[1]) * SCALE).round() as i32,
        )
    }
}

// plotters fills rectangles half-open: [(x0, y0), (x1, y1)) covers x0..x1 - 1.

/// Draws `text` with the 8x8 bitmap font, top-left at `(x, y)`, each font pixel a `scale`-sided
/// square.
pub fn draw_text<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    (x, y): (i32, i32),
    scale: i32,
    colour: RGBColor,
) -> Result<(), String> {
    for (n, ch) in text.chars().enumerate() {
        let code = ch as usize;
        let glyph = font8x8::legacy::BASIC_LEGACY
            .get(code)
            .copied()
            .unwrap_or(font8x8::legacy::BASIC_LEGACY[b'?' as usize]);
        let gx = x + n as i32 * 8 * scale;
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                // font8x8: bit 0 is the leftmost pixel.
                if bits & (1 << col) != 0 {
                    let px = gx + col * scale;
                    let py = y + row as i32 * scale;
                    area.draw(&Rectangle::new(
                        [(px, py), (px + scale, py + scale)],
                        colour.filled(),
                    ))
                    .map_err(|e| e.to_string())?;
                }
            }
        }
    }
    Ok(())
}

/// A value as a short label: 3 significant-ish digits, scientific outside 0.01..10000.
pub fn format_value(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(0.01..10_000.0).contains(&a) {
        format!("{v:.2e}")
    } else if a >= 100.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.3}")
    }
}

/// Draws the figure onto `root` (sized [`Layout::canvas`]).
pub fn render_values<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    maze: &Maze,
    grid: &GridLayout,
    goal_xy: [f64; 2],
    panels: &[ValuePanel<'_>],
) -> Result<(), String> {
    let layout = Layout::new(maze, panels.len());
    let (_, map_h) = layout.map_size();
    root.fill(&BACKGROUND).map_err(|e| e.to_string())?;
    let [dx, dy] = grid.cell_size();
    for (k, panel) in panels.iter().enumerate() {
        let lo = panel.values.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = panel
            .values
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        let span = hi - lo;
        let frac = |v: f64| if span > 0.0 { (v - lo) / span } else { 0.5 };
        for (p, &v) in grid.xy.iter().zip(panel.values) {
            let a = layout.to_pixel(k, [p[0] - dx / 2.0, p[1] + dy / 2.0]);
            let b = layout.to_pixel(k, [p[0] + dx / 2.0, p[1] - dy / 2.0]);
            root.draw(&Rectangle::new([a, b], viridis(frac(v)).filled()))
                .map_err(|e| e.to_string())?;
        }
        for w in maze.walls() {
            let (cx, cy, hx, hy) = (w.pos[0], w.pos[1], w.half_size[0], w.half_size[1]);
            let a = layout.to_pixel(k, [cx - hx, cy + hy]);
            let b = layout.to_pixel(k, [cx + hx, cy - hy]);
            root.draw(&Rectangle::new([a, b], WALL.filled()))
                .map_err(|e| e.to_string())?;
        }
        // Goal: a five-pointed star (the paper's red star), outlined in white.
        let (gx, gy) = layout.to_pixel(k, goal_xy);
        let star: Vec<(i32, i32)> = (0..10)
            .map(|m| {
                let r = if m % 2 == 0 { 11.0 } else { 4.5 };
                let t = std::f64::consts::PI * (m as f64 / 5.0 - 0.5);
                (
                    gx + (r * t.cos()).round() as i32,
                    gy + (r * t.sin()).round() as i32,
                )
            })
            .collect();
        root.draw(&Polygon::new(star.clone(), GOAL.filled()))
            .map_err(|e| e.to_string())?;
        let mut outline = star;
        outline.push(outline[0]);
        root.draw(&PathElement::new(outline, WHITE.stroke_width(1)))
            .map_err(|e| e.to_string())?;
        // Title.
        let (ox, oy) = layout.map_origin(k);
        draw_text(root, panel.label, (ox, 6), 2, BLACK)?;
        // Colour bar: top = max, bottom = min.
        let bx = ox + layout.map_size().0 as i32 + 10;
        for r in 0..map_h as i32 {
            let f = 1.0 - r as f64 / (map_h as f64 - 1.0).max(1.0);
            root.draw(&Rectangle::new(
                [(bx, oy + r), (bx + BAR_W as i32, oy + r + 1)],
                viridis(f).filled(),
            ))
            .map_err(|e| e.to_string())?;
        }
        let tx = bx + BAR_W as i32 + 4;
        draw_text(root, "max", (tx, oy), 1, BLACK)?;
        draw_text(root, &format_value(hi), (tx, oy + 10), 1, BLACK)?;
        let by = oy + map_h as i32;
        draw_text(root, "min", (tx, by - 18), 1, BLACK)?;
        draw_text(root, &format_value(lo), (tx, by - 8), 1, BLACK)?;
    }
    Ok(())
}

/// Checks the panels against the grid and writes the PNG.
pub fn plot_values(
    path: &Path,
    maze: &Maze,
    grid: &GridLayout,
    goal_xy: [f64; 2],
    panels: &[ValuePanel<'_>],
) -> Result<(), ValuePlotError> {
    if panels.is_empty() {
        return Err(ValuePlotError::Input(
            "no values to plot: pass at least one --values".into(),
        ));
    }
    for p in panels {
        if p.values.len() != grid.xy.len() {
            return Err(ValuePlotError::Input(format!(
                "panel '{}': expected {} values (one per state), found {}",
                p.label,
                grid.xy.len(),
                p.values.len()
            )));
        }
    }
    let (x0, x1, y0, y1) = maze.bounds();
    let [ex0, ex1, ey0, ey1] = grid.extent;
    if [x0 - ex0, x1 - ex1, y0 - ey0, y1 - ey1]
        .iter()
        .any(|d| d.abs() > 1e-3)
    {
        return Err(ValuePlotError::Input(format!(
            "states extent [{ex0}, {ex1}, {ey0}, {ey1}] is not this maze's [{x0}, {x1}, {y0}, {y1}] (states made for another maze?)"
        )));
    }
    let err = |msg: String| ValuePlotError::Draw {
        path: path.display().to_string(),
        msg,
    };
    let layout = Layout::new(maze, panels.len());
    crate::png::write_png(path, layout.canvas(), |root| {
        render_values(root, maze, grid, goal_xy, panels)
    })
    .map_err(err)
}
