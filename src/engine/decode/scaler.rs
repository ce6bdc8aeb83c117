//! swscale with its own slice threads: each frame's scaling (the costliest part of turning a
//! decoded picture into working planes) is shared between cores, where the single-threaded
//! API left it all on the thread every decoded frame waits for. Each slice scales its own
//! output rows from the whole picture, so the output is the same byte for byte.

use std::ffi::{CStr, c_int};

use ffmpeg::ffi;
use ffmpeg::format::Pixel;
use ffmpeg::frame;
use ffmpeg_next as ffmpeg;

/// Slice threads per scaler (clips are measured several at once in the service).
const SCALER_THREADS: i64 = 2;

/// An initialised swscale context.
pub(super) struct Scaler(*mut ffi::SwsContext);

impl Scaler {
    /// `from` pictures of `from_size` into `to` pictures of `to_size` with the area filter;
    /// `None` when swscale cannot convert between the formats.
    pub(super) fn area(
        from: Pixel,
        from_size: (u32, u32),
        to: Pixel,
        to_size: (u32, u32),
    ) -> Option<Self> {
        let options: [(&CStr, i64); 8] = [
            (c"srcw", from_size.0.into()),
            (c"srch", from_size.1.into()),
            (c"src_format", ffi::AVPixelFormat::from(from) as i64),
            (c"dstw", to_size.0.into()),
            (c"dsth", to_size.1.into()),
            (c"dst_format", ffi::AVPixelFormat::from(to) as i64),
            (c"sws_flags", i64::from(ffi::SWS_AREA)),
            (c"threads", SCALER_THREADS),
        ];
        // SAFETY: a fresh context is configured through its AVOptions (all of them exist in
        // FFmpeg ≥ 5) before it is initialised; it is freed here if anything fails.
        unsafe {
            let context = ffi::sws_alloc_context();
            if context.is_null() {
                return None;
            }
            let scaler = Self(context);
            for (name, value) in options {
                if ffi::av_opt_set_int(context.cast(), name.as_ptr(), value, 0) < 0 {
                    return None;
                }
            }
            let no_filter = std::ptr::null_mut();
            (ffi::sws_init_context(context, no_filter, no_filter) >= 0).then_some(scaler)
        }
    }

    pub(super) fn as_mut_ptr(&mut self) -> *mut ffi::SwsContext {
        self.0
    }

    /// Scales `source` into `output` (given its buffers at the first call, then reused).
    pub(super) fn run(&mut self, source: &frame::Video, output: &mut frame::Video) -> c_int {
        // SAFETY: both frames are valid; the source has the size and format the context was
        // made for (checked by the caller), and the output is either empty or a frame this
        // scaler filled before, so its buffers fit.
        unsafe { ffi::sws_scale_frame(self.0, output.as_mut_ptr(), source.as_ptr()) }
    }
}

impl Drop for Scaler {
    fn drop(&mut self) {
        // SAFETY: the context came from sws_alloc_context and is freed once.
        unsafe { ffi::sws_freeContext(self.0) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ffmpeg::software::scaling;

    /// A YUV 4:2:0 picture of pseudo-random samples.
    fn noise(width: u32, height: u32) -> frame::Video {
        let mut picture = frame::Video::new(Pixel::YUV420P, width, height);
        let mut state = 12345u32;
        for plane in 0..3 {
            for byte in picture.data_mut(plane) {
                state = state.wrapping_mul(1_103_515_245).wrapping_add(12345);
                *byte = (state >> 24) as u8;
            }
        }
        picture
    }

    fn rows(picture: &frame::Video) -> Vec<&[u8]> {
        let (stride, width) = (picture.stride(0), 3 * picture.width() as usize);
        (0..picture.height() as usize)
            .map(|y| &picture.data(0)[y * stride..y * stride + width])
            .collect()
    }

    #[test]
    fn sliced_scaling_matches_single_threaded_swscale_byte_for_byte() {
        super::super::init_ffmpeg();
        let (from, to) = ((642, 484), (213, 161));
        let source = noise(from.0, from.1);
        let mut sliced = Scaler::area(Pixel::YUV420P, from, Pixel::RGB24, to).unwrap();
        let mut threaded = frame::Video::empty();
        // Twice: the second call reuses the output's buffers.
        for _ in 0..2 {
            assert!(sliced.run(&source, &mut threaded) >= 0);
        }
        let mut single = scaling::Context::get(
            Pixel::YUV420P,
            from.0,
            from.1,
            Pixel::RGB24,
            to.0,
            to.1,
            scaling::Flags::AREA,
        )
        .unwrap();
        let mut reference = frame::Video::empty();
        single.run(&source, &mut reference).unwrap();
        assert_eq!((threaded.width(), threaded.height()), to);
        assert!(rows(&threaded) == rows(&reference));
    }
}
