//! Plots drawn in memory and written as PNG files with the project's one atomic write
//! (`lavl_datafiles::write_atomic`), so that a plot on disk is always a whole one and a failed
//! write keeps the previous file.

use std::path::Path;

use image::ImageEncoder;
use plotters::coord::Shift;
use plotters::prelude::*;

/// What a plot is drawn on.
pub type Canvas<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Draws a `width x height` RGB picture with `draw` and writes it to `path` as a PNG (missing
/// folders are made). Errors are the drawing's, the encoder's or the write's message.
pub fn write_png(
    path: &Path,
    (width, height): (u32, u32),
    draw: impl FnOnce(&Canvas<'_>) -> Result<(), String>,
) -> Result<(), String> {
    let mut rgb = vec![0u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        draw(&root)?;
        root.present().map_err(|e| e.to_string())?;
    }
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(&rgb, width, height, image::ColorType::Rgb8)
        .map_err(|e| e.to_string())?;
    lavl_datafiles::write_atomic(path, &png).map_err(|e| e.to_string())
}
