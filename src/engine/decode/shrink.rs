//! Shrinking a decoded picture to RGB24 at the working size with swscale's area filter.
//!
//! swscale's packed-RGB output runs its vertical filter in plain C: shrinking a 1048×1092
//! YUV clip straight to a 307×320 RGB24 picture cost about 40 % of decoding it. Shrinking
//! within YUV runs swscale's SIMD filters (about a seventh of that), and the small picture is
//! then turned to RGB here with swscale's own matrix. At 16 bits and with swscale's own chroma
//! layout for RGB output, the picture is swscale's direct one to within a level (at odd
//! widths; at even ones within the rounding of swscale's lookup tables).

use std::ffi::c_int;

use ffmpeg::software::scaling;
use ffmpeg::util::format::Pixel;
use ffmpeg::{color, ffi, frame};
use ffmpeg_next as ffmpeg;

use crate::engine::error::EngineError;

/// How each decoded picture becomes RGB24 at the working size.
pub(super) enum Shrink {
    /// RGB and palette sources: one step.
    Direct(scaling::Context),
    /// YUV sources: area-shrunk within YUV (at 16 bits, the source's range kept), then turned
    /// to RGB.
    ViaYuv {
        shrink: scaling::Context,
        small: frame::Video,
        to_rgb: YuvToRgb,
    },
}

impl Shrink {
    /// For pictures like `decoded`, `source` pixels (its crop) shrunk to `out`.
    pub(super) fn new(
        decoded: &frame::Video,
        source: (u32, u32),
        (out_w, out_h): (u32, u32),
    ) -> Result<Self, EngineError> {
        let format = decoded.format();
        let context = |dst: Pixel| {
            scaling::Context::get(
                format,
                source.0,
                source.1,
                dst,
                out_w,
                out_h,
                scaling::Flags::AREA,
            )
            .map_err(|error| {
                EngineError::UnsupportedCodec(format!(
                    "pixel format {} cannot be converted ({error})",
                    pixel_name(format)
                ))
            })
        };
        let Some(full_range) = yuv_full_range(format, decoded.color_range()) else {
            return Ok(Self::Direct(context(Pixel::RGB24)?));
        };
        // swscale's RGB output keeps half the chroma columns, each shared by two pixels,
        // except at odd widths, where it keeps every column.
        let shared_chroma = out_w % 2 == 0;
        let small = if shared_chroma {
            Pixel::YUV422P16LE
        } else {
            Pixel::YUV444P16LE
        };
        let mut shrink = context(small)?;
        // Within YUV no matrix applies, and the range is kept (not squeezed to limited).
        let any_matrix = ffi::SWS_CS_DEFAULT;
        set_colour_details(&mut shrink, any_matrix, full_range, Some(full_range));
        Ok(Self::ViaYuv {
            shrink,
            small: frame::Video::empty(),
            to_rgb: YuvToRgb::new(yuv_matrix(decoded.color_space()), full_range, shared_chroma),
        })
    }

    /// `decoded` (already cropped) shrunk into `rgb`, which is (re)made at the working size
    /// when it is not.
    pub(super) fn run(
        &mut self,
        decoded: &frame::Video,
        rgb: &mut frame::Video,
    ) -> Result<(), ffmpeg::Error> {
        match self {
            Self::Direct(scaler) => scaler.run(decoded, rgb),
            Self::ViaYuv {
                shrink,
                small,
                to_rgb,
            } => {
                shrink.run(decoded, small)?;
                let (width, height) = (small.width(), small.height());
                if rgb.format() != Pixel::RGB24 || (rgb.width(), rgb.height()) != (width, height) {
                    *rgb = frame::Video::new(Pixel::RGB24, width, height);
                }
                to_rgb.convert(small, rgb);
                Ok(())
            }
        }
    }
}

/// swscale's YUV to RGB matrix, on 8-bit levels.
pub(super) struct YuvToRgb {
    /// Pixels `2i` and `2i + 1` share chroma sample `i` (4:2:2), else each has its own (4:4:4).
    shared_chroma: bool,
    luma_gain: f32,
    luma_offset: f32,
    cr_to_r: f32,
    cb_to_b: f32,
    cb_to_g: f32,
    cr_to_g: f32,
}

impl YuvToRgb {
    /// swscale's coefficients for `matrix` (`SWS_CS_*`): given for limited-range chroma, and
    /// scaled by 224/255 for full range, as swscale does.
    fn new(matrix: c_int, full_range: bool, shared_chroma: bool) -> Self {
        // SAFETY: sws_getCoefficients points into swscale's static table of four ints.
        let table = unsafe { std::slice::from_raw_parts(ffi::sws_getCoefficients(matrix), 4) };
        let coefficient = |i: usize| table[i] as f32 / 65536.0;
        let (luma_gain, luma_offset, chroma_gain) = if full_range {
            (1.0, 0.0, 224.0 / 255.0)
        } else {
            (255.0 / 219.0, 16.0, 1.0)
        };
        Self {
            shared_chroma,
            luma_gain,
            luma_offset,
            cr_to_r: chroma_gain * coefficient(0),
            cb_to_b: chroma_gain * coefficient(1),
            cb_to_g: -chroma_gain * coefficient(2),
            cr_to_g: -chroma_gain * coefficient(3),
        }
    }

    /// `small` (16-bit planar YUV) into `rgb` (RGB24, the same size).
    fn convert(&self, small: &frame::Video, rgb: &mut frame::Video) {
        let (width, height) = (small.width() as usize, small.height() as usize);
        // Each row's levels, centred (chroma) and scaled (luma), one per pixel, then its
        // channels; each step a plain loop over one row, which the compiler turns into vector
        // instructions, and only the last interleaves the channels.
        let row_of = || vec![0.0f32; width];
        let (mut luma, mut cb, mut cr) = (row_of(), row_of(), row_of());
        let mut channels = [vec![0u8; width], vec![0u8; width], vec![0u8; width]];
        let rgb_stride = rgb.stride(0);
        let out = rgb.data_mut(0);
        for (y, out_row) in out.chunks_mut(rgb_stride).take(height).enumerate() {
            let row = |plane: usize| &small.data(plane)[y * small.stride(plane)..];
            Self::read_row(row(0), &mut luma, false, |level| {
                self.luma_gain * (level - self.luma_offset)
            });
            Self::read_row(row(1), &mut cb, self.shared_chroma, |level| level - 128.0);
            Self::read_row(row(2), &mut cr, self.shared_chroma, |level| level - 128.0);
            let [red, green, blue] = &mut channels;
            for ((r, &l), &v) in red.iter_mut().zip(&luma).zip(&cr) {
                *r = to_u8(l + self.cr_to_r * v);
            }
            for (((g, &l), &u), &v) in green.iter_mut().zip(&luma).zip(&cb).zip(&cr) {
                *g = to_u8(l + self.cb_to_g * u + self.cr_to_g * v);
            }
            for ((b, &l), &u) in blue.iter_mut().zip(&luma).zip(&cb) {
                *b = to_u8(l + self.cb_to_b * u);
            }
            let (pixels, _) = out_row[..3 * width].as_chunks_mut::<3>();
            for (((pixel, &r), &g), &b) in pixels.iter_mut().zip(&*red).zip(&*green).zip(&*blue) {
                *pixel = [r, g, b];
            }
        }
    }

    /// One row of 16-bit little-endian samples as 8-bit levels through `map`, into `row`
    /// (`shared`: each sample serves two pixels).
    fn read_row(bytes: &[u8], row: &mut [f32], shared: bool, map: impl Fn(f32) -> f32) {
        let (samples, _) = bytes.as_chunks::<2>();
        let level = |pair: &[u8; 2]| map(f32::from(u16::from_le_bytes(*pair)) / 256.0);
        if shared {
            let (pairs, odd) = row.as_chunks_mut::<2>();
            for (pixels, sample) in pairs.iter_mut().zip(samples) {
                *pixels = [level(sample); 2];
            }
            if let (Some(last), Some(sample)) = (odd.first_mut(), samples.get(pairs.len())) {
                *last = level(sample);
            }
        } else {
            for (pixel, sample) in row.iter_mut().zip(samples) {
                *pixel = level(sample);
            }
        }
    }
}

/// An 8-bit level from a value on the 0..255 scale: rounds half up, and saturates as `as u8`
/// does (NaN and anything below 0 to 0, anything above 255 to 255). The saturating cast
/// compiles to one scalar conversion per pixel, with NaN and range checks; clamped first, the
/// value converts unchecked, and a row of them turns into vector instructions.
fn to_u8(value: f32) -> u8 {
    let shifted = value + 0.5;
    let clamped = if shifted >= 0.0 {
        shifted.min(255.0)
    } else {
        0.0
    };
    // SAFETY: `clamped` is finite and within 0..=255 (NaN fails the comparison and becomes 0;
    // `min` takes +∞ to 255), so it fits an i32 and its truncation a u8.
    unsafe { clamped.to_int_unchecked::<i32>() as u8 }
}

pub(super) fn pixel_name(format: Pixel) -> &'static str {
    format
        .descriptor()
        .map_or("unknown", |descriptor| descriptor.name())
}

/// Whether a YUV format's samples span the full 0..255 (JPEG) range; `None` for RGB and
/// palette formats.
fn yuv_full_range(format: Pixel, range: color::Range) -> Option<bool> {
    let descriptor = format.descriptor()?;
    let rgb_or_palette = (ffi::AV_PIX_FMT_FLAG_RGB | ffi::AV_PIX_FMT_FLAG_PAL) as u64;
    // SAFETY: the descriptor pointer comes from FFmpeg's static pixel-format table.
    if unsafe { (*descriptor.as_ptr()).flags } & rgb_or_palette != 0 {
        return None;
    }
    Some(
        range == color::Range::JPEG
            || matches!(
                format,
                Pixel::YUVJ420P | Pixel::YUVJ422P | Pixel::YUVJ444P | Pixel::YUVJ440P
            ),
    )
}

/// swscale's table for the source's YUV matrix (phones tag BT.709 or BT.601); without it
/// every clip would be read as BT.601.
fn yuv_matrix(space: color::Space) -> c_int {
    match space {
        color::Space::BT709 => ffi::SWS_CS_ITU709,
        color::Space::FCC => ffi::SWS_CS_FCC,
        color::Space::SMPTE240M => ffi::SWS_CS_SMPTE240M,
        color::Space::BT2020NCL | color::Space::BT2020CL => ffi::SWS_CS_BT2020,
        _ => ffi::SWS_CS_DEFAULT,
    }
}

/// Tells swscale the source's YUV `matrix` and range, and the output's range where the output
/// is YUV too (`None`: swscale's own choice, right for RGB output).
fn set_colour_details(
    scaler: &mut scaling::Context,
    matrix: c_int,
    full_range: bool,
    output_full_range: Option<bool>,
) {
    // SAFETY: the context is valid; the get call fills plain out-parameters, and the tables
    // passed back are swscale's own static ones.
    unsafe {
        let context = scaler.as_mut_ptr();
        let (mut inv_table, mut table) = (std::ptr::null_mut(), std::ptr::null_mut());
        let (mut src_range, mut dst_range) = (0, 0);
        let (mut brightness, mut contrast, mut saturation) = (0, 0, 0);
        if ffi::sws_getColorspaceDetails(
            context,
            &mut inv_table,
            &mut src_range,
            &mut table,
            &mut dst_range,
            &mut brightness,
            &mut contrast,
            &mut saturation,
        ) < 0
        {
            return;
        }
        let matrix = ffi::sws_getCoefficients(matrix);
        let (table, dst_range) = match output_full_range {
            Some(full) => (matrix, c_int::from(full)),
            None => (table.cast_const(), dst_range),
        };
        ffi::sws_setColorspaceDetails(
            context,
            matrix,
            c_int::from(full_range),
            table,
            dst_range,
            brightness,
            contrast,
            saturation,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 4:2:0 picture with fine detail in luma and both chroma planes, tagged `space`/`range`.
    fn picture(format: Pixel, space: color::Space, range: color::Range) -> frame::Video {
        let (width, height) = (150u32, 110u32);
        let mut picture = frame::Video::new(format, width, height);
        picture.set_color_space(space);
        picture.set_color_range(range);
        for plane in 0..3 {
            let (w, h) = if plane == 0 {
                (width, height)
            } else {
                (width / 2, height / 2)
            };
            let stride = picture.stride(plane);
            let data = picture.data_mut(plane);
            for y in 0..h as usize {
                for x in 0..w as usize {
                    let wave = ((x as f64 * (0.03 + 0.02 * plane as f64)).sin()
                        + (y as f64 * 0.05).cos())
                        * 25.0;
                    data[y * stride + x] = (128.0 + wave).clamp(0.0, 255.0) as u8;
                }
            }
        }
        picture
    }

    /// swscale's own RGB24 shrink of `picture` to `out`, with its colour details.
    fn direct(picture: &frame::Video, full_range: bool, out: (u32, u32)) -> frame::Video {
        let format = picture.format();
        let (w, h) = (picture.width(), picture.height());
        let mut scaler = scaling::Context::get(
            format,
            w,
            h,
            Pixel::RGB24,
            out.0,
            out.1,
            scaling::Flags::AREA,
        )
        .unwrap();
        let matrix = yuv_matrix(picture.color_space());
        set_colour_details(&mut scaler, matrix, full_range, None);
        let mut rgb = frame::Video::empty();
        scaler.run(picture, &mut rgb).unwrap();
        rgb
    }

    #[test]
    fn shrinking_within_yuv_matches_swscales_direct_rgb() {
        let cases = [
            (Pixel::YUV420P, color::Space::BT709, color::Range::MPEG),
            (Pixel::YUV420P, color::Space::BT470BG, color::Range::MPEG),
            (Pixel::YUVJ420P, color::Space::BT470BG, color::Range::JPEG),
            (Pixel::YUV420P, color::Space::BT2020NCL, color::Range::JPEG),
        ];
        for ((format, space, range), out) in
            cases
                .into_iter()
                .zip([(61, 43), (60, 43), (61, 44), (60, 44)])
        {
            let picture = picture(format, space, range);
            let mut shrink = Shrink::new(&picture, (150, 110), out).unwrap();
            assert!(matches!(shrink, Shrink::ViaYuv { .. }));
            let mut ours = frame::Video::empty();
            shrink.run(&picture, &mut ours).unwrap();
            let full_range = yuv_full_range(format, range).unwrap();
            let theirs = direct(&picture, full_range, out);
            let mut worst = 0;
            for y in 0..out.1 as usize {
                let row =
                    |f: &frame::Video| f.data(0)[y * f.stride(0)..][..3 * out.0 as usize].to_vec();
                for (a, b) in row(&ours).iter().zip(row(&theirs)) {
                    worst = worst.max(a.abs_diff(b));
                }
            }
            // At even widths swscale's own RGB output goes through its 8-bit lookup tables,
            // which round coarser than the odd widths' arithmetic.
            let tolerance = if out.0 % 2 == 1 { 1 } else { 4 };
            assert!(
                worst <= tolerance,
                "{format:?} {space:?} {range:?} {out:?}: {worst} levels apart"
            );
        }
    }

    #[test]
    fn levels_round_half_up_and_saturate() {
        let cases = [
            (127.49, 127),
            (127.5, 128),
            (254.6, 255),
            (300.0, 255),
            (-0.4, 0),
            (-3.0, 0),
            (f32::NAN, 0),
            (f32::INFINITY, 255),
            (f32::NEG_INFINITY, 0),
        ];
        for (value, level) in cases {
            assert_eq!(to_u8(value), level, "{value}");
        }
    }

    #[test]
    fn rgb_sources_are_shrunk_in_one_step() {
        let picture = frame::Video::new(Pixel::RGB24, 40, 30);
        let shrink = Shrink::new(&picture, (40, 30), (20, 15)).unwrap();
        assert!(matches!(shrink, Shrink::Direct(_)));
    }
}
