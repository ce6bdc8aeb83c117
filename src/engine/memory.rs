//! What one measurement's memory comes to, worked out from the clip's facts before anything
//! is decoded, so a service can refuse a clip its workers cannot afford at upload time.
//!
//! The measurement streams its frames (see `pipeline::intake`): what it holds is the
//! decoder's pictures, one excerpt of working frames, the frames decoded while the excerpt
//! is measured and the analysis of that excerpt. None
//! of it grows with the clip's length; the decoder's part grows with the picture size. The
//! figures are upper bounds: measured peaks on synthetic clips came to 0.7–0.8 of them.

use super::decode::DECODE_THREADS;
use super::pipeline::{MAX_EXCERPT_FRAMES, MAX_QUEUED_FRAMES, MAX_WINDOW_FRAMES, WORKING_SIDE};
use super::types::ClipInfo;

const MIB: u64 = 1 << 20;
/// The process's own share before any clip: code, FFmpeg's libraries, the allocator's arenas.
const FIXED_BYTES: u64 = 64 * MIB;
/// Bytes per decoded 8-bit 4:2:0 pixel.
const DECODED_BYTES_PER_PIXEL: f64 = 1.5;
/// H.264/HEVC levels cap the decoded-picture buffer at about this many pixels (level 5.1:
/// 184 320 macroblocks), and at 16 pictures.
const MAX_DPB_PIXELS: f64 = 184_320.0 * 256.0;
const MAX_DPB_PICTURES: f64 = 16.0;
/// Pictures beyond the buffer: one per decoder thread, the conversion queue and slack.
const PICTURES_IN_FLIGHT: f64 = DECODE_THREADS as f64 + 6.0;
/// A working frame: an `f32` luma plane and 8-bit blue and red.
const WORKING_BYTES_PER_PIXEL: f64 = 6.0;
/// The tracker's image pyramids: `f32`, a third more for the coarser levels.
const TRACKING_BYTES_PER_PIXEL: f64 = 4.0 * 1.34;
/// One frame's polar spectra at the measuring detail (32 rings × 3 channels × 257 complex
/// `f32`), and a quarter more for the geometry search's coarser ones.
const SPECTRA_BYTES: f64 = 32.0 * 3.0 * 257.0 * 8.0 * 1.25;
/// Frame differences in one segment of the series past the excerpt.
const SEGMENT_SPECTRA: f64 = 64.0;

/// One measurement's memory, bytes, by part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MemoryEstimate {
    pub decoder: u64,
    pub frames: u64,
    pub analysis: u64,
    /// Everything, with the process's own share.
    pub total: u64,
}

/// The memory a measurement of this clip needs at most (no region of interest: the whole
/// picture is the worst case).
pub fn measurement_memory(info: &ClipInfo) -> MemoryEstimate {
    let picture = f64::from(info.width) * f64::from(info.height);
    let buffer = (MAX_DPB_PICTURES * picture).min(MAX_DPB_PIXELS.max(picture));
    let decoder = (buffer + PICTURES_IN_FLIGHT * picture) * DECODED_BYTES_PER_PIXEL;
    let longer = f64::from(info.width.max(info.height)).max(1.0);
    let shrink = (WORKING_SIDE as f64 / longer).min(1.0);
    let working = picture * shrink * shrink;
    let excerpt = info.frame_count.clamp(1, MAX_EXCERPT_FRAMES) as f64;
    let queued = info
        .frame_count
        .saturating_sub(MAX_EXCERPT_FRAMES)
        .min(MAX_QUEUED_FRAMES) as f64;
    let window = info.frame_count.clamp(1, MAX_WINDOW_FRAMES) as f64;
    let frames = (excerpt + queued) * working * WORKING_BYTES_PER_PIXEL;
    let analysis =
        window * working * TRACKING_BYTES_PER_PIXEL + (excerpt + SEGMENT_SPECTRA) * SPECTRA_BYTES;
    let (decoder, frames, analysis) = (decoder as u64, frames as u64, analysis as u64);
    MemoryEstimate {
        decoder,
        frames,
        analysis,
        total: FIXED_BYTES + decoder + frames + analysis,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clip(width: u32, height: u32, frame_count: usize) -> ClipInfo {
        ClipInfo {
            width,
            height,
            frame_count,
            ..ClipInfo::default()
        }
    }

    #[test]
    fn does_not_grow_with_the_clip_length() {
        let short = measurement_memory(&clip(1920, 1080, 200));
        let long = measurement_memory(&clip(1920, 1080, 3600));
        assert_eq!(short, long);
    }

    #[test]
    fn the_decoder_grows_with_the_picture_within_the_level_cap() {
        let hd = measurement_memory(&clip(1920, 1080, 900));
        let uhd = measurement_memory(&clip(3840, 2160, 900));
        // 1080p keeps 16 pictures (49.8 MB at 1.5 B/pixel); 2160p is capped by the level.
        assert!((hd.decoder as f64 - 24.0 * 1920.0 * 1080.0 * 1.5).abs() < 1.0);
        let cap = (MAX_DPB_PIXELS + 8.0 * 3840.0 * 2160.0) * 1.5;
        assert!((uhd.decoder as f64 - cap).abs() < 1.0);
        // Both measure on the same working size.
        assert_eq!(hd.frames, uhd.frames);
    }

    #[test]
    fn a_short_clip_needs_only_its_own_frames() {
        let few = measurement_memory(&clip(1280, 720, 10));
        let many = measurement_memory(&clip(1280, 720, 300));
        assert!(few.frames * 12 < many.frames, "{few:?} {many:?}");
    }
}
