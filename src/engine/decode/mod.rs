//! Decode stage: opens a clip with FFmpeg, times every frame by its own timestamp, applies the
//! rotation metadata and hands the pipeline small float planes at a working resolution.
//!
//! # Errors (stable mapping, exercised by `tests/decode.rs`)
//! - 0-byte file → [`EngineError::EmptyFile`]; missing or unreadable file → `Io`.
//! - Not parseable as media (text, random bytes) or a still image → `NotAVideo`.
//! - A container FFmpeg recognises from the file's first bytes but cannot open, e.g. an MP4
//!   cut short so its `moov` index is missing (an interrupted upload) → `CorruptVideo`. The
//!   split is made by sniffing the file's head with FFmpeg's own prober: "this is an MP4, but
//!   broken" is damage, "this is nothing FFmpeg knows" is not a video.
//! - No video stream (audio only, subtitles) → `NoVideoStream`; no decoder → `UnsupportedCodec`.
//! - Limits: the container's duration, frame count and picture size are checked right after
//!   opening, before any decoding (`TooLong`, `TooManyFrames`, `TooManyPixels`); video packets
//!   are counted and their time span measured while demuxing, for containers that do not say.
//! - Damage: a file cut mid-data, unreadable packets or decode errors. When at least half of the
//!   frames the container announces (and at least two) still decode, the clip is returned with
//!   a note in [`DecodedClip::notes`] (the pipeline surfaces it); otherwise `CorruptVideo`.
//!   No decodable frame at all is always `CorruptVideo`.
//!
//! # Timing
//! Each frame's time is its best-effort presentation timestamp × the stream time base, minus
//! the first frame's. Only when timestamps are missing, go backwards, or the container has none
//! (raw elementary streams) are frames timed by index at the caller's fps hint (else the
//! stream's declared rate), with a `tracing` warning and a note.
//!
//! `measured_fps` is 1 / the mean of the regular intervals (those not hiding a dropped frame):
//! phone clips alternate interval lengths, which biases a bare median by about 1 %.
//!
//! Whole-clip facts in [`ClipInfo`] cover the whole file even when a window stops decoding
//! early: the remaining packets are still demuxed (cheap, no decoding) for their timestamps.
//! Dropped frames: an interval over 1.5 × the median interval hides round(interval/median) − 1
//! frames. Duplicated frames: a frame with its predecessor's timestamp (whole clip), or one
//! whose working grey plane differs from its predecessor's by a mean absolute difference
//! under 0.05 (frames decoded up to the window end).

mod convert;
mod demux;
mod pass;
mod shrink;
mod source;
mod timeline;

use std::path::Path;
use std::sync::Once;
use std::time::Instant;

use ffmpeg_next as ffmpeg;

use super::error::EngineError;
use super::image::Frame;
use super::types::{ClipInfo, DecodeLimits, Roi, TimeWindow};
use demux::{Flow, drive};
use pass::{Pass, decode_pass};
use source::Source;
use timeline::{Timeline, analyse_timeline};

/// Decoder threads per clip (FFmpeg frame threading); the service runs several clips at once.
pub const DECODE_THREADS: usize = 2;
/// Working size the pipeline uses unless told otherwise: the longer side, pixels.
pub const DEFAULT_WORKING_SIDE: usize = 400;
/// Smallest accepted working side: below it no tracker finds features.
pub const MIN_WORKING_SIDE: usize = 16;
/// An interval this many times the median one hides at least one dropped frame.
const DROPPED_FRAME_INTERVAL_RATIO: f64 = 1.5;
/// A damaged clip is still measured when at least this share of its announced frames decode.
const MIN_DECODABLE_SHARE: f64 = 0.5;
/// Demuxers may skip a few unreadable packets and resync; past this many the file is given up.
const MAX_UNREADABLE_PACKETS: usize = 100;

/// What the pipeline wants out of one clip.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodeRequest {
    /// Only frames whose time lies in the window are returned (all when `None`).
    pub window: Option<TimeWindow>,
    /// Crop, in display pixels (after rotation).
    pub roi: Option<Roi>,
    /// The longer side of the (cropped) picture is scaled down to at most this; never up.
    pub max_working_side: usize,
    /// Frame rate to assume when the clip's timestamps are unusable.
    pub fps_hint: Option<f64>,
}

impl Default for DecodeRequest {
    fn default() -> Self {
        Self {
            window: None,
            roi: None,
            max_working_side: DEFAULT_WORKING_SIDE,
            fps_hint: None,
        }
    }
}

/// An RGB8 picture, rows packed (`width * 3` bytes each).
#[derive(Debug, Clone, PartialEq)]
pub struct PreviewImage {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

/// What decoding learned about a clip besides its frames.
#[derive(Debug, Clone)]
pub struct ClipReading {
    /// Whole-clip facts (see the module docs for what "whole" covers).
    pub info: ClipInfo,
    /// Working pixels per display pixel (≤ 1).
    pub scale: f64,
    /// Display-pixel position of the working picture's top-left corner (the ROI corner, after
    /// aligning it to the chroma grid; else (0, 0)).
    pub origin: (f64, f64),
    /// The first frame handed over, in RGB, same size and orientation as its planes.
    pub preview_rgb: PreviewImage,
    /// Things a person should know about how the clip was read (damage, timing fallback).
    pub notes: Vec<String>,
}

impl ClipReading {
    /// Display-pixel coordinates of a working-pixel position (pixel centres at integers):
    /// `display = origin + (working + 0.5) / scale − 0.5`.
    pub fn to_display(&self, x: f64, y: f64) -> (f64, f64) {
        (
            self.origin.0 + (x + 0.5) / self.scale - 0.5,
            self.origin.1 + (y + 0.5) / self.scale - 0.5,
        )
    }

    /// Working-pixel coordinates of a display-pixel position (inverse of [`Self::to_display`]).
    pub fn to_working(&self, x: f64, y: f64) -> (f64, f64) {
        (
            (x - self.origin.0 + 0.5) * self.scale - 0.5,
            (y - self.origin.1 + 0.5) * self.scale - 0.5,
        )
    }
}

/// A decoded clip at working resolution, every frame in memory (for tests and pictures; the
/// measurement streams its frames through a [`FrameSink`] instead).
///
/// Memory: each frame holds an `f32` luma plane and 8-bit blue and red, 6 bytes per working
/// pixel (1 MB at 400×434).
#[derive(Debug, Clone)]
pub struct DecodedClip {
    pub reading: ClipReading,
    /// Frames whose time lies in the window, upright as displayed, at working resolution.
    pub frames: Vec<Frame>,
}

/// What a [`FrameSink`] makes of the next frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Want {
    Take,
    /// Not converted at all, which is most of the cost of a frame beyond decoding it.
    Skip,
    /// Decode no more frames (the rest of the file is still demuxed for its timestamps).
    Stop,
}

/// Where a decode pass hands its frames, one at a time in presentation order, on the
/// caller's thread. While it works on a frame the decoder runs ahead by a few frames only,
/// then waits: memory stays bounded whatever the clip's length.
pub trait FrameSink {
    /// How the camera read the pictures out, told once before the first frame.
    fn readout(&mut self, readout: Readout);
    /// Whether the frame at `t_s` (inside the request's window) is wanted.
    fn wants(&mut self, t_s: f64) -> Result<Want, EngineError>;
    /// Takes one wanted frame.
    fn take(&mut self, frame: Frame) -> Result<(), EngineError>;
    /// The clip's timestamps turned out unusable and decoding starts again, timing frames by
    /// their index: forget every frame taken so far.
    fn restart(&mut self);
}

/// Which way, in the working picture, the sensor read its rows out, and over how many
/// working pixels the whole picture was read: a rolling shutter's timing within a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Readout {
    /// Unit vector (working pixels) along which later rows lie.
    pub direction: (f64, f64),
    /// Working pixels from the first row read to the last.
    pub span_px: f64,
}

impl Readout {
    /// How much later than `from` the point `to` was read, as a fraction of the whole
    /// readout (negative when earlier).
    pub fn fraction(&self, from: (f64, f64), to: (f64, f64)) -> f64 {
        let along = (to.0 - from.0) * self.direction.0 + (to.1 - from.1) * self.direction.1;
        along / self.span_px
    }
}

/// Keeps every frame.
struct Collect(Vec<Frame>);

impl FrameSink for Collect {
    fn readout(&mut self, _readout: Readout) {}

    fn wants(&mut self, _t_s: f64) -> Result<Want, EngineError> {
        Ok(Want::Take)
    }

    fn take(&mut self, frame: Frame) -> Result<(), EngineError> {
        self.0.push(frame);
        Ok(())
    }

    fn restart(&mut self) {
        self.0.clear();
    }
}

/// What a bare decode of a whole clip cost.
#[derive(Debug, Clone, PartialEq)]
pub struct BareDecodeStats {
    pub frames: usize,
    /// Wall time for opening the file and decoding every frame.
    pub seconds: f64,
    pub width: u32,
    pub height: u32,
}

/// Reads the clip's facts without decoding it: opens it, checks the limits, demuxes the packets
/// for their timestamps and decodes the first frame to prove the stream is decodable.
/// Duplicates are counted from timestamps only (no pixels are compared).
pub fn probe(path: &Path, limits: &DecodeLimits) -> Result<ClipInfo, EngineError> {
    let mut source = Source::open(path, limits)?;
    let mut first_frame = None;
    let demuxed = drive(&mut source, limits, &mut |decoded| {
        first_frame = Some((decoded.width(), decoded.height()));
        Ok(Flow::Stop)
    })?;
    let (width, height) = first_frame.ok_or_else(no_frame_error)?;
    source.check_pixels(width, height, limits)?;
    let timeline = match source.packet_timeline(&demuxed.packet_pts) {
        Some(times) => Timeline::Measured(analyse_timeline(&times)),
        None => Timeline::ByIndex(source.declared_rate.unwrap_or(0.0)),
    };
    let frame_count = demuxed.packet_pts.len();
    let available = frame_count.saturating_sub(demuxed.decode_errors);
    source.assess_damage(&demuxed, available, &timeline)?;
    Ok(source.clip_info(width, height, frame_count, &timeline, 0))
}

/// Decodes the clip into memory: see the module docs.
pub fn decode(
    path: &Path,
    limits: &DecodeLimits,
    request: &DecodeRequest,
) -> Result<DecodedClip, EngineError> {
    let mut frames = Collect(Vec::new());
    let reading = stream(path, limits, request, &mut frames)?;
    Ok(DecodedClip {
        reading,
        frames: frames.0,
    })
}

/// Decodes the clip, handing each frame in the request's window to `sink` as it is ready.
pub fn stream(
    path: &Path,
    limits: &DecodeLimits,
    request: &DecodeRequest,
    sink: &mut dyn FrameSink,
) -> Result<ClipReading, EngineError> {
    validate_request(request)?;
    let source = Source::open(path, limits)?;
    let timing = if source.has_timestamps {
        Timing::Timestamps
    } else {
        fallback_timing(&source, request, "the container carries no timestamps")?
    };
    match decode_pass(source, limits, request, timing, sink)? {
        Pass::Done(reading) => Ok(reading),
        Pass::TimestampsBroken(reason) => {
            // Start again so every frame is timed the same way.
            sink.restart();
            let source = Source::open(path, limits)?;
            let timing = fallback_timing(&source, request, &reason)?;
            match decode_pass(source, limits, request, timing, sink)? {
                Pass::Done(reading) => Ok(reading),
                Pass::TimestampsBroken(reason) => Err(EngineError::CorruptVideo(reason)),
            }
        }
    }
}

/// Decodes every frame of the clip without converting it (the benchmark's baseline).
pub fn bare_decode(path: &Path) -> Result<BareDecodeStats, EngineError> {
    let limits = DecodeLimits {
        max_duration_s: f64::INFINITY,
        max_frames: usize::MAX,
        max_pixels: u64::MAX,
    };
    let started = Instant::now();
    let mut source = Source::open(path, &limits)?;
    let demuxed = drive(&mut source, &limits, &mut |_| Ok(Flow::Continue))?;
    if demuxed.decoded == 0 {
        return Err(no_frame_error());
    }
    Ok(BareDecodeStats {
        frames: demuxed.decoded,
        seconds: started.elapsed().as_secs_f64(),
        width: source.decoder.width(),
        height: source.decoder.height(),
    })
}

fn init_ffmpeg() {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        // On FFmpeg ≥ 5 this only registers devices and cannot fail.
        let _ = ffmpeg::init();
        // Every failure reaches the caller as an EngineError; FFmpeg's own messages would
        // only clutter the CLI's stderr and the service's logs.
        ffmpeg::util::log::set_level(ffmpeg::util::log::Level::Quiet);
    });
}

fn no_frame_error() -> EngineError {
    EngineError::CorruptVideo("no frame of the video stream could be decoded".into())
}

fn validate_request(request: &DecodeRequest) -> Result<(), EngineError> {
    if request.max_working_side < MIN_WORKING_SIDE {
        return Err(EngineError::InvalidOptions(format!(
            "working side {} px is below the minimum of {MIN_WORKING_SIDE} px",
            request.max_working_side
        )));
    }
    if let Some(fps) = request.fps_hint
        && !(fps.is_finite() && fps > 0.0 && fps <= 10_000.0)
    {
        return Err(EngineError::InvalidOptions(format!(
            "fps hint {fps} must lie in (0, 10000]"
        )));
    }
    if let Some(roi) = request.roi
        && (roi.width == 0 || roi.height == 0)
    {
        return Err(EngineError::InvalidOptions(format!(
            "ROI {}×{} is empty",
            roi.width, roi.height
        )));
    }
    Ok(())
}

/// How frames get their times.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Timing {
    Timestamps,
    /// Frame `i` at `i / fps`.
    FrameIndex {
        fps: f64,
    },
}

fn fallback_timing(
    source: &Source,
    request: &DecodeRequest,
    reason: &str,
) -> Result<Timing, EngineError> {
    let (fps, origin) = match (request.fps_hint, source.declared_rate) {
        (Some(fps), _) => (fps, "the fps hint"),
        (None, Some(fps)) => (fps, "the stream's declared rate"),
        (None, None) => {
            return Err(EngineError::CorruptVideo(format!(
                "{reason} and the stream declares no frame rate: give an fps hint"
            )));
        }
    };
    tracing::warn!(%reason, fps, origin, "timing frames by their index, not by timestamps");
    Ok(Timing::FrameIndex { fps })
}
