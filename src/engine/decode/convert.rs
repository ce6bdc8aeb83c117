//! Turning decoded pictures into working frames: crop, scale, rotate upright, split colour.

use std::ffi::c_int;

use ffmpeg::util::format::Pixel;
use ffmpeg::{ffi, frame};
use ffmpeg_next as ffmpeg;

use super::shrink::{Shrink, pixel_name};
use super::source::display_size;
use super::{DecodeRequest, PreviewImage, Readout, no_frame_error};
use crate::engine::error::EngineError;
use crate::engine::image::{Colour, Frame, Plane};
use crate::engine::types::{DecodeLimits, Roi};

/// A rectangle `[x0, x1) × [y0, y1)` in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Rect {
    x0: u32,
    y0: u32,
    x1: u32,
    y1: u32,
}

impl Rect {
    fn width(&self) -> u32 {
        self.x1 - self.x0
    }

    fn height(&self) -> u32 {
        self.y1 - self.y0
    }
}

/// The ROI as a rectangle inside a `width × height` display picture.
pub(super) fn roi_rect(roi: &Roi, width: u32, height: u32) -> Result<Rect, EngineError> {
    let x1 = u64::from(roi.x) + u64::from(roi.width);
    let y1 = u64::from(roi.y) + u64::from(roi.height);
    if x1 > u64::from(width) || y1 > u64::from(height) {
        return Err(EngineError::InvalidOptions(format!(
            "ROI {},{},{},{} does not lie inside the {width}×{height} picture",
            roi.x, roi.y, roi.width, roi.height
        )));
    }
    Ok(Rect {
        x0: roi.x,
        y0: roi.y,
        x1: x1 as u32,
        y1: y1 as u32,
    })
}

/// Maps a display rectangle to the coded picture (`coded_w × coded_h`) it comes from, for a
/// picture shown turned `rotation` degrees clockwise; [`coded_to_display`] is the inverse.
fn display_to_coded(rect: Rect, rotation: u32, coded_w: u32, coded_h: u32) -> Rect {
    let Rect { x0, y0, x1, y1 } = rect;
    match rotation {
        // Display (x, y) shows coded (y, H−1−x).
        90 => Rect {
            x0: y0,
            x1: y1,
            y0: coded_h - x1,
            y1: coded_h - x0,
        },
        // Display (x, y) shows coded (W−1−x, H−1−y).
        180 => Rect {
            x0: coded_w - x1,
            x1: coded_w - x0,
            y0: coded_h - y1,
            y1: coded_h - y0,
        },
        // Display (x, y) shows coded (W−1−y, x).
        270 => Rect {
            x0: coded_w - y1,
            x1: coded_w - y0,
            y0: x0,
            y1: x1,
        },
        _ => rect,
    }
}

/// The coded rectangle `rect` as it shows on the display: the inverse of
/// [`display_to_coded`], which is the same map for the opposite turn of the displayed picture.
fn coded_to_display(rect: Rect, rotation: u32, coded_w: u32, coded_h: u32) -> Rect {
    let (width, height) = display_size(coded_w, coded_h, rotation);
    display_to_coded(rect, (360 - rotation) % 360, width, height)
}

/// The display direction of later coded rows for a picture shown turned `rotation` degrees
/// clockwise (see [`display_to_coded`]: at 90° display x runs against the coded rows, at 270°
/// with them).
fn readout_direction(rotation: u32) -> (f64, f64) {
    match rotation {
        90 => (-1.0, 0.0),
        180 => (0.0, -1.0),
        270 => (1.0, 0.0),
        _ => (0.0, 1.0),
    }
}

/// How decoded pictures become working frames: crop (in coded pixels), shrink to RGB24 with
/// swscale's area filter, turn upright, split into luma and opponent colour.
pub(super) struct Plan {
    /// Full decoded picture: size and format every frame must keep.
    pub(super) source_size: (u32, u32),
    source_format: Pixel,
    /// Crop in coded pixels, its corner aligned to the chroma grid.
    crop: Rect,
    rotation: u32,
    shrink: Shrink,
    rgb: frame::Video,
    pub(super) scale: f64,
    pub(super) origin: (f64, f64),
}

impl Plan {
    pub(super) fn new(
        decoded: &frame::Video,
        rotation: u32,
        request: &DecodeRequest,
        limits: &DecodeLimits,
    ) -> Result<Self, EngineError> {
        let (coded_w, coded_h) = (decoded.width(), decoded.height());
        if coded_w == 0 || coded_h == 0 {
            return Err(no_frame_error());
        }
        if u64::from(coded_w) * u64::from(coded_h) > limits.max_pixels {
            let (width, height) = display_size(coded_w, coded_h, rotation);
            return Err(EngineError::TooManyPixels {
                width,
                height,
                limit: limits.max_pixels,
            });
        }
        let (display_w, display_h) = display_size(coded_w, coded_h, rotation);
        let region = match &request.roi {
            Some(roi) => roi_rect(roi, display_w, display_h)?,
            None => Rect {
                x0: 0,
                y0: 0,
                x1: display_w,
                y1: display_h,
            },
        };
        let mut crop = display_to_coded(region, rotation, coded_w, coded_h);
        // Start the crop on a chroma sample so subsampled chroma stays registered with luma.
        let format = decoded.format();
        if let Some(descriptor) = format.descriptor() {
            crop.x0 -= crop.x0 % (1 << descriptor.log2_chroma_w());
            crop.y0 -= crop.y0 % (1 << descriptor.log2_chroma_h());
        }
        let shown = coded_to_display(crop, rotation, coded_w, coded_h);
        let longer = crop.width().max(crop.height()) as f64;
        let scale = (request.max_working_side as f64 / longer).min(1.0);
        let out_w = ((crop.width() as f64 * scale).round() as u32).max(1);
        let out_h = ((crop.height() as f64 * scale).round() as u32).max(1);
        let shrink = Shrink::new(decoded, (crop.width(), crop.height()), (out_w, out_h))?;
        Ok(Self {
            source_size: (coded_w, coded_h),
            source_format: format,
            crop,
            rotation,
            shrink,
            rgb: frame::Video::empty(),
            scale,
            origin: (f64::from(shown.x0), f64::from(shown.y0)),
        })
    }

    pub(super) fn convert(
        &mut self,
        decoded: &mut frame::Video,
        t_s: f64,
    ) -> Result<Frame, EngineError> {
        let (coded_w, coded_h) = self.source_size;
        if (decoded.width(), decoded.height()) != self.source_size
            || decoded.format() != self.source_format
        {
            return Err(EngineError::CorruptVideo(format!(
                "the picture changes from {coded_w}×{coded_h} {} to {}×{} {} mid-clip",
                pixel_name(self.source_format),
                decoded.width(),
                decoded.height(),
                pixel_name(decoded.format())
            )));
        }
        if self.crop.width() != coded_w || self.crop.height() != coded_h {
            // SAFETY: `decoded` is our own reference to the decoder's frame; the crop lies
            // inside the picture, and av_frame_apply_cropping only moves the data pointers and
            // shrinks the size within the same buffers.
            let status = unsafe {
                let raw = decoded.as_mut_ptr();
                (*raw).crop_left = self.crop.x0 as usize;
                (*raw).crop_top = self.crop.y0 as usize;
                (*raw).crop_right = (coded_w - self.crop.x1) as usize;
                (*raw).crop_bottom = (coded_h - self.crop.y1) as usize;
                ffi::av_frame_apply_cropping(raw, ffi::AV_FRAME_CROP_UNALIGNED as c_int)
            };
            if status < 0 {
                return Err(EngineError::CorruptVideo(format!(
                    "cannot crop the {} picture",
                    pixel_name(self.source_format)
                )));
            }
        }
        self.shrink.run(decoded, &mut self.rgb).map_err(|error| {
            EngineError::CorruptVideo(format!("cannot convert a frame ({error})"))
        })?;
        Ok(self.planes(t_s))
    }

    /// Where display pixel `(0, y)` of the working picture is in the RGB buffer, and the step to
    /// `(1, y)`, in bytes. Turning the picture upright is just a different walk over the rows.
    fn display_row_walk(&self, y: usize) -> (isize, isize) {
        let stride = self.rgb.stride(0) as isize;
        let (w, h) = (self.rgb.width() as isize, self.rgb.height() as isize);
        let y = y as isize;
        match self.rotation {
            90 => ((h - 1) * stride + 3 * y, -stride),
            180 => ((h - 1 - y) * stride + 3 * (w - 1), -3),
            270 => (3 * (w - 1 - y), stride),
            _ => (y * stride, 3),
        }
    }

    /// How the sensor read the picture out, in working pixels: the coded picture's rows top
    /// to bottom (as phones read them), turned as the display turns them, over the whole
    /// coded height (a crop shows part of the readout, at the same pace).
    pub(super) fn readout(&self) -> Readout {
        Readout {
            direction: readout_direction(self.rotation),
            span_px: f64::from(self.source_size.1) * self.scale,
        }
    }

    fn display_dims(&self) -> (usize, usize) {
        let (w, h) = display_size(self.rgb.width(), self.rgb.height(), self.rotation);
        (w as usize, h as usize)
    }

    /// Luma Y = 0.299 R + 0.587 G + 0.114 B on the 0..255 scale, with the blue and red it
    /// comes from (the opponent pair B − Y, R − Y is read from them, see [`Colour`]). Inverse:
    /// G = (Y − 0.299 R − 0.114 B) / 0.587.
    fn planes(&self, t_s: f64) -> Frame {
        let (width, height) = self.display_dims();
        let data = self.rgb.data(0);
        let mut gray = vec![0.0f32; width * height];
        let mut blue = vec![0u8; width * height];
        let mut red = vec![0u8; width * height];
        let rows = gray
            .chunks_exact_mut(width)
            .zip(blue.chunks_exact_mut(width))
            .zip(red.chunks_exact_mut(width));
        let luma = |r: u8, g: u8, b: u8| {
            0.299 * f32::from(r) + 0.587 * f32::from(g) + 0.114 * f32::from(b)
        };
        for (y, ((gray_row, blue_row), red_row)) in rows.enumerate() {
            let (mut offset, step) = self.display_row_walk(y);
            let outputs = gray_row.iter_mut().zip(blue_row).zip(red_row);
            if step == 3 {
                // Upright rows are contiguous: a plain walk the compiler can vectorise.
                let row = &data[offset as usize..offset as usize + 3 * width];
                for (((luma_out, b_out), r_out), pixel) in outputs.zip(row.chunks_exact(3)) {
                    let (r, g, b) = (pixel[0], pixel[1], pixel[2]);
                    (*luma_out, *b_out, *r_out) = (luma(r, g, b), b, r);
                }
                continue;
            }
            for ((luma_out, b_out), r_out) in outputs {
                let at = offset as usize;
                let (r, g, b) = (data[at], data[at + 1], data[at + 2]);
                (*luma_out, *b_out, *r_out) = (luma(r, g, b), b, r);
                offset += step;
            }
        }
        Frame {
            t_s,
            gray: Plane {
                width,
                height,
                data: gray,
            },
            colour: Colour::BlueRed([blue, red]),
        }
    }

    /// The last converted frame as upright RGB8.
    pub(super) fn preview(&self) -> PreviewImage {
        let (width, height) = self.display_dims();
        let data = self.rgb.data(0);
        let mut rgb = Vec::with_capacity(width * height * 3);
        for y in 0..height {
            let (mut offset, step) = self.display_row_walk(y);
            for _ in 0..width {
                let at = offset as usize;
                rgb.extend_from_slice(&data[at..at + 3]);
                offset += step;
            }
        }
        PreviewImage {
            width: width as u32,
            height: height as u32,
            rgb,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rectangles_survive_the_round_trip_through_every_rotation() {
        let rect = Rect {
            x0: 3,
            y0: 10,
            x1: 20,
            y1: 14,
        };
        for rotation in [0, 90, 180, 270] {
            let (coded_w, coded_h) = display_size(40, 30, rotation);
            let coded = display_to_coded(rect, rotation, coded_w, coded_h);
            assert_eq!(coded.width() * coded.height(), rect.width() * rect.height());
            assert_eq!(
                coded_to_display(coded, rotation, coded_w, coded_h),
                rect,
                "{rotation}°"
            );
        }
        // 90° clockwise: the coded top-left corner shows at the display's top-right.
        let corner = Rect {
            x0: 0,
            y0: 0,
            x1: 1,
            y1: 1,
        };
        let shown = coded_to_display(corner, 90, 40, 30);
        assert_eq!((shown.x0, shown.y0), (29, 0));
        let shown = coded_to_display(corner, 270, 40, 30);
        assert_eq!((shown.x0, shown.y0), (0, 39));
    }

    #[test]
    fn the_readout_runs_down_the_coded_rows_at_every_rotation() {
        let pixel = |x: u32, y: u32| Rect {
            x0: x,
            y0: y,
            x1: x + 1,
            y1: y + 1,
        };
        for rotation in [0, 90, 180, 270] {
            let (coded_w, coded_h) = display_size(40, 30, rotation);
            let (dx, dy) = readout_direction(rotation);
            let (x, y) = (10u32, 12u32);
            let next = pixel(
                x.checked_add_signed(dx as i32).unwrap(),
                y.checked_add_signed(dy as i32).unwrap(),
            );
            let here = display_to_coded(pixel(x, y), rotation, coded_w, coded_h);
            let there = display_to_coded(next, rotation, coded_w, coded_h);
            assert_eq!(
                (there.x0, there.y0),
                (here.x0, here.y0 + 1),
                "{rotation}°: one step along the readout is the next coded row"
            );
        }
    }
}
