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

use std::ffi::c_int;
use std::io::Read;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Once, mpsc};
use std::time::Instant;

use ffmpeg::format::stream::Disposition;
use ffmpeg::software::scaling;
use ffmpeg::util::format::Pixel;
use ffmpeg::{Packet, Rational, codec, color, ffi, format, frame, media};
use ffmpeg_next as ffmpeg;

use super::error::EngineError;
use super::image::{Frame, Plane};
use super::types::{ClipInfo, DecodeLimits, Roi, TimeWindow};

/// Decoder threads per clip (FFmpeg frame threading); the service runs several clips at once.
pub const DECODE_THREADS: usize = 2;
/// Working size the pipeline uses unless told otherwise: the longer side, pixels.
pub const DEFAULT_WORKING_SIDE: usize = 400;
/// Smallest accepted working side: below it no tracker finds features.
pub const MIN_WORKING_SIDE: usize = 16;
/// Mean absolute grey difference (0..255 scale) under which a frame repeats its predecessor.
const DUPLICATE_MEAN_ABS_DIFF: f32 = 0.05;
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

/// A decoded clip at working resolution.
///
/// Memory: each frame holds three `f32` planes, 12 bytes per working pixel (2 MB at 400×434).
#[derive(Debug, Clone)]
pub struct DecodedClip {
    /// Whole-clip facts (see the module docs for what "whole" covers).
    pub info: ClipInfo,
    /// Frames whose time lies in the window, upright as displayed, at working resolution.
    pub frames: Vec<Frame>,
    /// Working pixels per display pixel (≤ 1).
    pub scale: f64,
    /// Display-pixel position of the working picture's top-left corner (the ROI corner, after
    /// aligning it to the chroma grid; else (0, 0)).
    pub origin: (f64, f64),
    /// The first returned frame in RGB, same size and orientation as its planes.
    pub preview_rgb: PreviewImage,
    /// Things a person should know about how the clip was read (damage, timing fallback).
    pub notes: Vec<String>,
}

impl DecodedClip {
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

/// Decodes the clip for the pipeline: see the module docs.
pub fn decode(
    path: &Path,
    limits: &DecodeLimits,
    request: &DecodeRequest,
) -> Result<DecodedClip, EngineError> {
    validate_request(request)?;
    let source = Source::open(path, limits)?;
    let timing = if source.has_timestamps {
        Timing::Timestamps
    } else {
        fallback_timing(&source, request, "the container carries no timestamps")?
    };
    match decode_pass(source, limits, request, timing)? {
        Pass::Done(clip) => Ok(clip),
        Pass::TimestampsBroken(reason) => {
            // Start again so every frame is timed the same way.
            let source = Source::open(path, limits)?;
            let timing = fallback_timing(&source, request, &reason)?;
            match decode_pass(source, limits, request, timing)? {
                Pass::Done(clip) => Ok(clip),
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

/// An opened clip: its demuxer, the chosen video stream's facts and an opened decoder.
struct Source {
    input: format::context::Input,
    stream_index: usize,
    time_base: Rational,
    decoder: ffmpeg::decoder::Video,
    container: String,
    codec: String,
    /// Clockwise degrees a viewer sees the coded picture turned by: 0, 90, 180 or 270.
    rotation: u32,
    /// The stream's average frame rate, when it declares one.
    nominal_fps: Option<f64>,
    /// Average frame rate, else the base rate: only for timing by frame index.
    declared_rate: Option<f64>,
    /// The video stream's own duration, when the container records one.
    stream_duration_s: Option<f64>,
    /// The video stream's duration, else the whole file's (which may include longer audio).
    container_duration_s: Option<f64>,
    /// Frame count from the container's index (MP4 and MOV have one).
    indexed_frames: Option<usize>,
    /// False for raw elementary streams, whose "timestamps" the demuxer makes up.
    has_timestamps: bool,
    /// Coded picture size from the stream parameters (0 when unknown).
    coded_size: (u32, u32),
}

impl Source {
    fn open(path: &Path, limits: &DecodeLimits) -> Result<Self, EngineError> {
        init_ffmpeg();
        let metadata = std::fs::metadata(path)?;
        if metadata.is_dir() {
            return Err(EngineError::NotAVideo(format!(
                "{} is a directory",
                path.display()
            )));
        }
        if metadata.len() == 0 {
            return Err(EngineError::EmptyFile);
        }
        let input = format::input(path).map_err(|error| open_failure(path, error))?;
        let format_name = input.format().name().to_string();
        if format_name == "image2" || format_name.ends_with("_pipe") {
            return Err(EngineError::NotAVideo(format!(
                "a still image ({format_name}), not a video"
            )));
        }
        let has_timestamps =
            unsafe { (*(*input.as_ptr()).iformat).flags } & ffi::AVFMT_NOTIMESTAMPS == 0;

        let is_attached_picture =
            |stream: &ffmpeg::Stream| stream.disposition().contains(Disposition::ATTACHED_PIC);
        let stream = input
            .streams()
            .best(media::Type::Video)
            .filter(|stream| !is_attached_picture(stream))
            .or_else(|| {
                input.streams().find(|stream| {
                    stream.parameters().medium() == media::Type::Video
                        && !is_attached_picture(stream)
                })
            })
            .ok_or(EngineError::NoVideoStream)?;
        let stream_index = stream.index();
        let time_base = stream.time_base();
        let parameters = stream.parameters();
        let codec_id = parameters.id();
        let codec_name = codec_id.name().to_string();
        let coded_size = unsafe {
            let raw = parameters.as_ptr();
            ((*raw).width.max(0) as u32, (*raw).height.max(0) as u32)
        };
        let rotation = stream_rotation(&stream);
        let rate = |r: Rational| (r.numerator() > 0 && r.denominator() > 0).then(|| f64::from(r));
        let nominal_fps = rate(stream.avg_frame_rate());
        let declared_rate = nominal_fps.or_else(|| rate(stream.rate()));
        let stream_duration_s = (stream.duration() != ffi::AV_NOPTS_VALUE && stream.duration() > 0)
            .then(|| stream.duration() as f64 * f64::from(time_base));
        let file_duration_s = (input.duration() != ffi::AV_NOPTS_VALUE && input.duration() > 0)
            .then(|| input.duration() as f64 / f64::from(ffi::AV_TIME_BASE));
        let container_duration_s = stream_duration_s.or(file_duration_s);
        let indexed_frames = (stream.frames() > 0).then_some(stream.frames() as usize);

        if ffmpeg::decoder::find(codec_id).is_none() {
            return Err(EngineError::UnsupportedCodec(codec_name));
        }
        let mut context = codec::Context::from_parameters(parameters).map_err(|error| {
            EngineError::CorruptVideo(format!("unusable {codec_name} stream parameters ({error})"))
        })?;
        context.set_threading(codec::threading::Config {
            kind: codec::threading::Type::Frame,
            ..codec::threading::Config::count(DECODE_THREADS)
        });
        let mut decoder = context
            .decoder()
            .video()
            .map_err(|error| EngineError::UnsupportedCodec(format!("{codec_name} ({error})")))?;
        decoder.set_packet_time_base(time_base);

        let source = Self {
            container: container_label(&input, &format_name, path),
            input,
            stream_index,
            time_base,
            decoder,
            codec: codec_name,
            rotation,
            nominal_fps,
            declared_rate,
            stream_duration_s,
            container_duration_s,
            indexed_frames,
            has_timestamps,
            coded_size,
        };
        if let Some(duration_s) = source.container_duration_s
            && duration_s > limits.max_duration_s
        {
            return Err(EngineError::TooLong {
                duration_s,
                limit_s: limits.max_duration_s,
            });
        }
        if let Some(frames) = source.indexed_frames
            && frames > limits.max_frames
        {
            return Err(EngineError::TooManyFrames {
                limit: limits.max_frames,
            });
        }
        source.check_pixels(coded_size.0, coded_size.1, limits)?;
        Ok(source)
    }

    fn check_pixels(
        &self,
        width: u32,
        height: u32,
        limits: &DecodeLimits,
    ) -> Result<(), EngineError> {
        if u64::from(width) * u64::from(height) > limits.max_pixels {
            let (width, height) = display_size(width, height, self.rotation);
            return Err(EngineError::TooManyPixels {
                width,
                height,
                limit: limits.max_pixels,
            });
        }
        Ok(())
    }

    /// Packet times (seconds from the earliest) in presentation order, when every packet has one.
    fn packet_timeline(&self, packet_pts: &[Option<i64>]) -> Option<Vec<f64>> {
        if !self.has_timestamps {
            return None;
        }
        let mut pts: Vec<i64> = packet_pts.iter().copied().collect::<Option<_>>()?;
        pts.sort_unstable();
        let first = *pts.first()?;
        let tick = f64::from(self.time_base);
        Some(pts.iter().map(|&p| (p - first) as f64 * tick).collect())
    }

    /// Errors out, or explains, when the file is damaged; see the module docs.
    /// `available` is how many frames decoded (or, past a stopped decode, could).
    fn assess_damage(
        &self,
        demuxed: &Demuxed,
        available: usize,
        timeline: &Timeline,
    ) -> Result<Vec<String>, EngineError> {
        let from_index = self.indexed_frames;
        // Only the video stream's own duration: a file's may be an audio track's.
        let from_duration = match (self.stream_duration_s, timeline.fps()) {
            (Some(duration), Some(fps)) => Some((duration * fps).round() as usize),
            _ => None,
        };
        let packets = demuxed.packet_pts.len();
        let truncated = match (from_index, from_duration) {
            (Some(expected), _) => packets < expected,
            // Durations are rounded and the last frame's length is a guess: allow slack.
            (None, Some(expected)) => (packets as f64) < 0.95 * expected as f64 - 1.0,
            (None, None) => false,
        };
        let expected = from_index.or(from_duration).unwrap_or(packets).max(packets);
        let mut notes = Vec::new();
        if truncated {
            notes.push(format!(
                "the file ends early: {packets} of {expected} frames are present"
            ));
        }
        if let Some(error) = &demuxed.read_error {
            notes.push(format!(
                "reading stopped at a damaged part of the file ({error})"
            ));
        }
        if demuxed.unreadable_packets > 0 {
            notes.push(format!(
                "{} unreadable packets were skipped",
                demuxed.unreadable_packets
            ));
        }
        if demuxed.decode_errors > 0 {
            notes.push(format!("{} frames failed to decode", demuxed.decode_errors));
        }
        if demuxed.concealed_frames > 0 {
            notes.push(format!(
                "{} frames decoded with errors concealed",
                demuxed.concealed_frames
            ));
        }
        if notes.is_empty() {
            return Ok(notes);
        }
        if available < 2 || (available as f64) < MIN_DECODABLE_SHARE * expected as f64 {
            return Err(EngineError::CorruptVideo(format!(
                "only {available} of {expected} frames could be decoded: {}",
                notes.join("; ")
            )));
        }
        for note in &notes {
            tracing::warn!(note = %note, "damaged clip");
        }
        Ok(notes)
    }

    fn clip_info(
        &self,
        coded_width: u32,
        coded_height: u32,
        frame_count: usize,
        timeline: &Timeline,
        pixel_duplicates: usize,
    ) -> ClipInfo {
        let (width, height) = display_size(coded_width, coded_height, self.rotation);
        let (measured_fps, dropped, same_time, span) = match timeline {
            Timeline::Measured(stats) => (
                stats.mean_regular_interval.map_or(0.0, |dt| 1.0 / dt),
                stats.dropped_frames,
                stats.same_time_frames,
                stats.span_s + stats.mean_regular_interval.unwrap_or(0.0),
            ),
            Timeline::ByIndex(fps) => {
                let span = if *fps > 0.0 {
                    frame_count as f64 / fps
                } else {
                    0.0
                };
                (*fps, 0, 0, span)
            }
        };
        ClipInfo {
            container: self.container.clone(),
            codec: self.codec.clone(),
            width,
            height,
            rotation_deg: self.rotation as i32,
            duration_s: self.container_duration_s.unwrap_or(span),
            frame_count,
            measured_fps,
            nominal_fps: self.nominal_fps,
            dropped_frames: dropped,
            duplicated_frames: same_time + pixel_duplicates,
        }
    }
}

/// Maps a failure to open the file: damage if FFmpeg recognises the container from its head,
/// else not a video.
fn open_failure(path: &Path, error: ffmpeg::Error) -> EngineError {
    if let ffmpeg::Error::Other { errno } = error
        && errno != ffmpeg::util::error::EINVAL
    {
        return EngineError::Io(std::io::Error::from_raw_os_error(errno));
    }
    match sniff_container(path) {
        Some(container) => EngineError::CorruptVideo(format!(
            "the {container} container cannot be read ({error}); the file is probably truncated"
        )),
        None => EngineError::NotAVideo(format!("no known media format ({error})")),
    }
}

/// Runs FFmpeg's format prober on the file's head (without the file name, so an extension
/// alone proves nothing). Returns the format's description when it is confident.
fn sniff_container(path: &Path) -> Option<String> {
    const HEAD_BYTES: u64 = 64 * 1024;
    let mut head = Vec::new();
    std::fs::File::open(path)
        .ok()?
        .take(HEAD_BYTES)
        .read_to_end(&mut head)
        .ok()?;
    let size = head.len();
    head.resize(size + ffi::AVPROBE_PADDING_SIZE as usize, 0);
    let probe_data = ffi::AVProbeData {
        filename: c"".as_ptr(),
        buf: head.as_mut_ptr(),
        buf_size: size as c_int,
        mime_type: std::ptr::null(),
    };
    let mut score: c_int = 0;
    // SAFETY: `probe_data` points into `head`, which outlives the call and carries the
    // zeroed padding the prober may read past the end.
    let found = unsafe { ffi::av_probe_input_format3(&probe_data, 1, &mut score) };
    if found.is_null() || score < ffi::AVPROBE_SCORE_MAX / 4 {
        return None;
    }
    // SAFETY: a non-null AVInputFormat from the prober is a static table entry.
    let name = unsafe {
        let format = &*found;
        let text = if format.long_name.is_null() {
            format.name
        } else {
            format.long_name
        };
        std::ffi::CStr::from_ptr(text)
            .to_string_lossy()
            .into_owned()
    };
    Some(name)
}

/// A short, familiar container name: FFmpeg names demuxers by family ("mov,mp4,m4a,…").
fn container_label(input: &format::context::Input, format_name: &str, path: &Path) -> String {
    let family = format_name.split(',').next().unwrap_or(format_name);
    match family {
        "mov" => {
            let brand = input
                .metadata()
                .get("major_brand")
                .unwrap_or("")
                .to_string();
            if brand.starts_with("qt") {
                "mov"
            } else {
                "mp4"
            }
            .to_string()
        }
        "matroska" => {
            let webm = path
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("webm"));
            if webm { "webm" } else { "matroska" }.to_string()
        }
        other => other.to_string(),
    }
}

/// The display matrix's rotation as a viewer sees it: degrees clockwise, 0/90/180/270.
fn stream_rotation(stream: &ffmpeg::Stream) -> u32 {
    let matrix_rotation = stream.side_data().find_map(|side_data| {
        let data = side_data.data();
        (side_data.kind() == ffmpeg::packet::side_data::Type::DisplayMatrix
            && data.len() >= 9 * std::mem::size_of::<i32>())
        // SAFETY: a display matrix is nine i32s; side-data buffers are malloc'd, so aligned.
        .then(|| unsafe { ffi::av_display_rotation_get(data.as_ptr().cast::<i32>()) })
    });
    // FFmpeg's angle is counter-clockwise; a legacy `rotate` tag is already clockwise.
    let clockwise = match matrix_rotation {
        Some(ccw) if ccw.is_finite() => -ccw,
        _ => stream
            .metadata()
            .get("rotate")
            .and_then(|tag| tag.trim().parse::<f64>().ok())
            .unwrap_or(0.0),
    };
    let quarter_turns = (clockwise / 90.0).round();
    if (clockwise - 90.0 * quarter_turns).abs() > 1.0 {
        tracing::warn!(
            rotation_deg = clockwise,
            "rotation metadata is not a multiple of 90°: using the nearest"
        );
    }
    (quarter_turns as i64).rem_euclid(4) as u32 * 90
}

fn display_size(width: u32, height: u32, rotation: u32) -> (u32, u32) {
    if rotation % 180 == 90 {
        (height, width)
    } else {
        (width, height)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Flow {
    Continue,
    Stop,
}

/// What demuxing (and decoding, until told to stop) the video stream found.
#[derive(Debug, Default)]
struct Demuxed {
    /// Every video packet's pts, in file order.
    packet_pts: Vec<Option<i64>>,
    decoded: usize,
    /// Decoding stopped before the end (the caller had what it needed).
    stopped_early: bool,
    decode_errors: usize,
    concealed_frames: usize,
    unreadable_packets: usize,
    read_error: Option<String>,
}

/// Demuxes the whole file, sending video packets to the decoder and decoded frames to
/// `on_frame` until it says stop; the rest of the file is only demuxed (for timestamps).
/// Enforces the frame-count and duration limits as packets arrive.
fn drive(
    source: &mut Source,
    limits: &DecodeLimits,
    on_frame: &mut dyn FnMut(&mut frame::Video) -> Result<Flow, EngineError>,
) -> Result<Demuxed, EngineError> {
    let mut demuxed = Demuxed::default();
    let mut decoded_frame = frame::Video::empty();
    let mut decoding = true;
    let (mut pts_min, mut pts_max) = (i64::MAX, i64::MIN);
    let tick = f64::from(source.time_base);
    loop {
        let mut packet = Packet::empty();
        match packet.read(&mut source.input) {
            Ok(()) => {}
            Err(ffmpeg::Error::Eof) => break,
            Err(ffmpeg::Error::InvalidData)
                if demuxed.unreadable_packets < MAX_UNREADABLE_PACKETS =>
            {
                demuxed.unreadable_packets += 1;
                continue;
            }
            Err(error) => {
                demuxed.read_error = Some(error.to_string());
                break;
            }
        }
        if packet.stream() != source.stream_index {
            continue;
        }
        demuxed.packet_pts.push(packet.pts());
        if demuxed.packet_pts.len() > limits.max_frames {
            return Err(EngineError::TooManyFrames {
                limit: limits.max_frames,
            });
        }
        if let Some(pts) = packet.pts() {
            pts_min = pts_min.min(pts);
            pts_max = pts_max.max(pts);
            let span_s = (pts_max - pts_min) as f64 * tick;
            if span_s > limits.max_duration_s {
                return Err(EngineError::TooLong {
                    duration_s: span_s,
                    limit_s: limits.max_duration_s,
                });
            }
        }
        if !decoding {
            continue;
        }
        let mut sent = source.decoder.send_packet(&packet);
        if sent
            == Err(ffmpeg::Error::Other {
                errno: ffmpeg::util::error::EAGAIN,
            })
        {
            // The decoder wants its output read first; then it takes the packet.
            if receive_frames(source, &mut decoded_frame, &mut demuxed, on_frame)? == Flow::Stop {
                decoding = false;
                demuxed.stopped_early = true;
                continue;
            }
            sent = source.decoder.send_packet(&packet);
        }
        if sent.is_err() {
            demuxed.decode_errors += 1;
        }
        if receive_frames(source, &mut decoded_frame, &mut demuxed, on_frame)? == Flow::Stop {
            decoding = false;
            demuxed.stopped_early = true;
        }
    }
    if decoding && source.decoder.send_eof().is_ok() {
        receive_frames(source, &mut decoded_frame, &mut demuxed, on_frame)?;
    }
    Ok(demuxed)
}

fn receive_frames(
    source: &mut Source,
    decoded_frame: &mut frame::Video,
    demuxed: &mut Demuxed,
    on_frame: &mut dyn FnMut(&mut frame::Video) -> Result<Flow, EngineError>,
) -> Result<Flow, EngineError> {
    loop {
        match source.decoder.receive_frame(decoded_frame) {
            Ok(()) => {
                demuxed.decoded += 1;
                if decoded_frame.is_corrupt() || decoded_frame.has_decode_errors() {
                    demuxed.concealed_frames += 1;
                }
                if on_frame(decoded_frame)? == Flow::Stop {
                    return Ok(Flow::Stop);
                }
            }
            Err(ffmpeg::Error::Eof) => return Ok(Flow::Continue),
            Err(ffmpeg::Error::Other { errno }) if errno == ffmpeg::util::error::EAGAIN => {
                return Ok(Flow::Continue);
            }
            Err(_) => {
                demuxed.decode_errors += 1;
                return Ok(Flow::Continue);
            }
        }
    }
}

/// Interval statistics of a clip's frame times.
#[derive(Debug, Clone, PartialEq)]
struct TimelineStats {
    /// Median of the positive intervals; `None` with fewer than two distinct times.
    median_interval: Option<f64>,
    /// Mean of the regular intervals (positive, not hiding a dropped frame). Phones alternate
    /// intervals (33.0, 34.0, 33.0 ms for 30 fps), so the median alone is biased by ~1 %.
    mean_regular_interval: Option<f64>,
    dropped_frames: usize,
    /// Frames sharing their predecessor's time.
    same_time_frames: usize,
    /// Last time minus first.
    span_s: f64,
}

/// Whole-clip timing, measured from timestamps or assumed from a rate.
#[derive(Debug, Clone, PartialEq)]
enum Timeline {
    Measured(TimelineStats),
    /// Timed by frame index at this rate (0 = unknown).
    ByIndex(f64),
}

impl Timeline {
    fn fps(&self) -> Option<f64> {
        match self {
            Self::Measured(stats) => stats.mean_regular_interval.map(|dt| 1.0 / dt),
            Self::ByIndex(fps) => (*fps > 0.0).then_some(*fps),
        }
    }
}

/// `times` in presentation order, seconds.
fn analyse_timeline(times: &[f64]) -> TimelineStats {
    let mut intervals = Vec::with_capacity(times.len());
    let mut same_time_frames = 0;
    for pair in times.windows(2) {
        let dt = pair[1] - pair[0];
        if dt > 0.0 {
            intervals.push(dt);
        } else {
            same_time_frames += 1;
        }
    }
    let median_interval = super::stats::median(&intervals);
    let dropped_frames = median_interval.map_or(0, |median| {
        intervals
            .iter()
            .filter(|&&dt| dt > DROPPED_FRAME_INTERVAL_RATIO * median)
            .map(|&dt| ((dt / median).round() as usize).saturating_sub(1))
            .sum()
    });
    let regular: Vec<f64> = median_interval.map_or_else(Vec::new, |median| {
        intervals
            .iter()
            .copied()
            .filter(|&dt| dt <= DROPPED_FRAME_INTERVAL_RATIO * median)
            .collect()
    });
    let mean_regular_interval = super::stats::mean(&regular);
    let span_s = match (times.first(), times.last()) {
        (Some(first), Some(last)) => last - first,
        _ => 0.0,
    };
    TimelineStats {
        median_interval,
        mean_regular_interval,
        dropped_frames,
        same_time_frames,
        span_s,
    }
}

enum Pass {
    Done(DecodedClip),
    /// Timestamps turned out unusable; decode again timing frames by index.
    TimestampsBroken(String),
}

fn decode_pass(
    mut source: Source,
    limits: &DecodeLimits,
    request: &DecodeRequest,
    timing: Timing,
) -> Result<Pass, EngineError> {
    // Fail fast on an ROI outside the picture, before decoding anything.
    if let Some(roi) = request.roi
        && source.coded_size.0 > 0
        && source.coded_size.1 > 0
    {
        let (width, height) =
            display_size(source.coded_size.0, source.coded_size.1, source.rotation);
        roi_rect(&roi, width, height)?;
    }
    // The analysis works on pictures a third of the coded size or less, where deblocking makes
    // no measurable difference: skipping it saves a good part of the decoding work.
    source
        .decoder
        .skip_loop_filter(ffmpeg::codec::discard::Discard::All);
    // Decoding is driven from its own thread while this one converts (scales, turns upright,
    // splits colour) in decoding order: the decoder's own threads keep the cores busy only
    // part of the time, and converting between packets would stall them. The working frames
    // are allocated here, on the caller's thread, so their memory goes back where it came
    // from when the caller drops them.
    let (sender, receiver) = mpsc::sync_channel::<Decoded>(CONVERSION_QUEUE);
    let failed = AtomicBool::new(false);
    let mut clock = Clock {
        window: request.window,
        timing,
        tick: f64::from(source.time_base),
        first_ts: None,
        prev_ts: None,
        index: 0,
        times: Vec::new(),
        broken: None,
    };
    let mut converter = Converter {
        request,
        limits,
        rotation: source.rotation,
        plan: None,
        frames: Vec::new(),
        skipped_gray: None,
        pixel_duplicates: 0,
        preview: None,
    };
    let (demuxed, conversion) = std::thread::scope(|scope| {
        let (source, clock, failed) = (&mut source, &mut clock, &failed);
        let decoder = scope.spawn(move || {
            drive(source, limits, &mut |decoded| {
                if failed.load(Ordering::Relaxed) {
                    return Ok(Flow::Stop);
                }
                let Some(decoded) = clock.on_frame(decoded) else {
                    return Ok(Flow::Stop);
                };
                // The converter hangs up only after an error, which it reports itself.
                Ok(match sender.send(decoded) {
                    Ok(()) => Flow::Continue,
                    Err(_) => Flow::Stop,
                })
            })
        });
        let conversion = receiver
            .iter()
            .try_for_each(|decoded| converter.take(decoded));
        if conversion.is_err() {
            failed.store(true, Ordering::Relaxed);
        }
        drop(receiver);
        let demuxed = decoder
            .join()
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        (demuxed, conversion)
    });
    conversion?;
    let demuxed = demuxed?;
    if let Some(reason) = clock.broken {
        return Ok(Pass::TimestampsBroken(reason));
    }
    let Some(plan) = converter.plan.as_ref() else {
        return Err(no_frame_error());
    };

    let timeline = match timing {
        Timing::FrameIndex { fps } => Timeline::ByIndex(fps),
        Timing::Timestamps => {
            let times = if demuxed.stopped_early {
                source.packet_timeline(&demuxed.packet_pts)
            } else {
                None
            };
            Timeline::Measured(analyse_timeline(times.as_deref().unwrap_or(&clock.times)))
        }
    };
    let (frame_count, available) = if demuxed.stopped_early {
        let packets = demuxed.packet_pts.len();
        (packets, packets.saturating_sub(demuxed.decode_errors))
    } else {
        (demuxed.decoded, demuxed.decoded)
    };
    let mut notes = source.assess_damage(&demuxed, available, &timeline)?;
    if let Timing::FrameIndex { fps } = timing {
        notes.push(format!(
            "the clip's timestamps are unusable: frames are timed by their index at {fps:.3} fps"
        ));
    }
    let info = source.clip_info(
        plan.source_size.0,
        plan.source_size.1,
        frame_count,
        &timeline,
        converter.pixel_duplicates,
    );
    let Some(preview_rgb) = converter.preview else {
        let window = request
            .window
            .expect("without a window every frame is returned");
        let last = clock.times.last().copied().unwrap_or(0.0);
        return Err(EngineError::InvalidOptions(format!(
            "the window {}–{} s holds no frame: the frames decoded span 0–{last:.3} s",
            window.start_s, window.end_s
        )));
    };
    Ok(Pass::Done(DecodedClip {
        info,
        frames: converter.frames,
        scale: plan.scale,
        origin: plan.origin,
        preview_rgb,
        notes,
    }))
}

/// Decoded frames waiting for conversion: enough to keep the decoder busy while a frame is
/// converted, few enough to hold little memory.
const CONVERSION_QUEUE: usize = 4;

/// One decoded picture on its way to the converter, with its time.
struct Decoded {
    picture: frame::Video,
    t_s: f64,
    /// It shares its predecessor's timestamp (a repeat the timeline already counts).
    same_time: bool,
    /// It lies in the requested window and is returned.
    keep: bool,
}

/// Per-frame timing of [`decode`], on the thread that feeds the decoder: timestamps, their
/// sanity, and the window's end.
struct Clock {
    window: Option<TimeWindow>,
    timing: Timing,
    /// Seconds per time-base tick.
    tick: f64,
    first_ts: Option<i64>,
    prev_ts: Option<i64>,
    index: usize,
    /// Time of every frame decoded before the window end.
    times: Vec<f64>,
    broken: Option<String>,
}

impl Clock {
    /// Times the decoder's picture and takes it over; `None` ends decoding (past the window,
    /// or timestamps that cannot be used).
    fn on_frame(&mut self, decoded: &mut frame::Video) -> Option<Decoded> {
        let ts = decoded.timestamp();
        let (t, same_time) = match self.timing {
            Timing::Timestamps => {
                let Some(ts) = ts else {
                    self.broken = Some(format!("frame {} has no timestamp", self.index));
                    return None;
                };
                if self.prev_ts.is_some_and(|prev| ts < prev) {
                    self.broken = Some(format!("timestamps go backwards at frame {}", self.index));
                    return None;
                }
                let first = *self.first_ts.get_or_insert(ts);
                ((ts - first) as f64 * self.tick, self.prev_ts == Some(ts))
            }
            Timing::FrameIndex { fps } => (self.index as f64 / fps, false),
        };
        self.prev_ts = ts;
        self.index += 1;
        if self.window.is_some_and(|window| t > window.end_s) {
            return None;
        }
        self.times.push(t);
        Some(Decoded {
            // The decoder refills an empty frame with its next picture.
            picture: std::mem::replace(decoded, frame::Video::empty()),
            t_s: t,
            same_time,
            keep: self.window.is_none_or(|window| window.contains(t)),
        })
    }
}

/// Per-frame conversion of [`decode`], on the caller's thread: working frames and duplicate
/// detection, in decoding order.
struct Converter<'a> {
    request: &'a DecodeRequest,
    limits: &'a DecodeLimits,
    rotation: u32,
    plan: Option<Plan>,
    frames: Vec<Frame>,
    /// Grey plane of the previous frame when it fell before the window (else it is the last
    /// kept frame's).
    skipped_gray: Option<Plane>,
    pixel_duplicates: usize,
    preview: Option<PreviewImage>,
}

impl Converter<'_> {
    fn take(&mut self, mut decoded: Decoded) -> Result<(), EngineError> {
        if self.plan.is_none() {
            self.plan = Some(Plan::new(
                &decoded.picture,
                self.rotation,
                self.request,
                self.limits,
            )?);
        }
        let plan = self
            .plan
            .as_mut()
            .expect("the plan is made from the first frame");
        let frame = plan.convert(&mut decoded.picture, decoded.t_s)?;
        let previous_gray = self
            .skipped_gray
            .as_ref()
            .or_else(|| self.frames.last().map(|kept| &kept.gray));
        if !decoded.same_time
            && previous_gray
                .is_some_and(|prev| mean_abs_diff(prev, &frame.gray) < DUPLICATE_MEAN_ABS_DIFF)
        {
            self.pixel_duplicates += 1;
        }
        if decoded.keep {
            if self.preview.is_none() {
                self.preview = Some(plan.preview());
            }
            self.skipped_gray = None;
            self.frames.push(frame);
        } else {
            self.skipped_gray = Some(frame.gray);
        }
        Ok(())
    }
}

fn mean_abs_diff(a: &Plane, b: &Plane) -> f32 {
    if a.width != b.width || a.height != b.height || a.data.is_empty() {
        return f32::INFINITY;
    }
    let sum: f64 = a
        .data
        .iter()
        .zip(&b.data)
        .map(|(x, y)| f64::from((x - y).abs()))
        .sum();
    (sum / a.data.len() as f64) as f32
}

/// A rectangle `[x0, x1) × [y0, y1)` in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Rect {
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
fn roi_rect(roi: &Roi, width: u32, height: u32) -> Result<Rect, EngineError> {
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

/// How decoded pictures become working frames: crop (in coded pixels), scale to RGB24 with
/// swscale's area filter, turn upright, split into luma and opponent colour.
struct Plan {
    /// Full decoded picture: size and format every frame must keep.
    source_size: (u32, u32),
    source_format: Pixel,
    /// Crop in coded pixels, its corner aligned to the chroma grid.
    crop: Rect,
    rotation: u32,
    scaler: scaling::Context,
    rgb: frame::Video,
    scale: f64,
    origin: (f64, f64),
}

impl Plan {
    fn new(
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
        let mut scaler = scaling::Context::get(
            format,
            crop.width(),
            crop.height(),
            Pixel::RGB24,
            out_w,
            out_h,
            scaling::Flags::AREA,
        )
        .map_err(|error| {
            EngineError::UnsupportedCodec(format!(
                "pixel format {} cannot be converted ({error})",
                pixel_name(format)
            ))
        })?;
        set_colour_details(
            &mut scaler,
            format,
            decoded.color_space(),
            decoded.color_range(),
        );
        Ok(Self {
            source_size: (coded_w, coded_h),
            source_format: format,
            crop,
            rotation,
            scaler,
            rgb: frame::Video::empty(),
            scale,
            origin: (f64::from(shown.x0), f64::from(shown.y0)),
        })
    }

    fn convert(&mut self, decoded: &mut frame::Video, t_s: f64) -> Result<Frame, EngineError> {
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
        self.scaler.run(decoded, &mut self.rgb).map_err(|error| {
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

    fn display_dims(&self) -> (usize, usize) {
        let (w, h) = display_size(self.rgb.width(), self.rgb.height(), self.rotation);
        (w as usize, h as usize)
    }

    /// Luma Y = 0.299 R + 0.587 G + 0.114 B and the opponent pair (B − Y, R − Y), all on the
    /// 0..255 scale. Inverse: R = Y + (R − Y), B = Y + (B − Y), G = (Y − 0.299 R − 0.114 B) / 0.587.
    fn planes(&self, t_s: f64) -> Frame {
        let (width, height) = self.display_dims();
        let data = self.rgb.data(0);
        let mut gray = vec![0.0f32; width * height];
        let mut b_minus_y = vec![0.0f32; width * height];
        let mut r_minus_y = vec![0.0f32; width * height];
        let rows = gray
            .chunks_exact_mut(width)
            .zip(b_minus_y.chunks_exact_mut(width))
            .zip(r_minus_y.chunks_exact_mut(width));
        let split = |(r, g, b): (f32, f32, f32)| {
            let luma = 0.299 * r + 0.587 * g + 0.114 * b;
            (luma, b - luma, r - luma)
        };
        for (y, ((gray_row, b_row), r_row)) in rows.enumerate() {
            let (mut offset, step) = self.display_row_walk(y);
            let outputs = gray_row.iter_mut().zip(b_row).zip(r_row);
            if step == 3 {
                // Upright rows are contiguous: a plain walk the compiler can vectorise.
                let row = &data[offset as usize..offset as usize + 3 * width];
                for (((luma_out, b_out), r_out), pixel) in outputs.zip(row.chunks_exact(3)) {
                    let rgb = (
                        f32::from(pixel[0]),
                        f32::from(pixel[1]),
                        f32::from(pixel[2]),
                    );
                    (*luma_out, *b_out, *r_out) = split(rgb);
                }
                continue;
            }
            for ((luma_out, b_out), r_out) in outputs {
                let at = offset as usize;
                let rgb = (
                    f32::from(data[at]),
                    f32::from(data[at + 1]),
                    f32::from(data[at + 2]),
                );
                (*luma_out, *b_out, *r_out) = split(rgb);
                offset += step;
            }
        }
        let plane = |data| Plane {
            width,
            height,
            data,
        };
        Frame {
            t_s,
            gray: plane(gray),
            chroma: [plane(b_minus_y), plane(r_minus_y)],
        }
    }

    /// The last converted frame as upright RGB8.
    fn preview(&self) -> PreviewImage {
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

fn pixel_name(format: Pixel) -> &'static str {
    format
        .descriptor()
        .map_or("unknown", |descriptor| descriptor.name())
}

/// Tells swscale the source's YUV matrix and range (phones tag BT.709 or BT.601, limited
/// range); without it every clip would be read as BT.601.
fn set_colour_details(
    scaler: &mut scaling::Context,
    format: Pixel,
    space: color::Space,
    range: color::Range,
) {
    let Some(descriptor) = format.descriptor() else {
        return;
    };
    // SAFETY: the descriptor pointer comes from FFmpeg's static pixel-format table.
    let is_rgb = unsafe { (*descriptor.as_ptr()).flags } & ffi::AV_PIX_FMT_FLAG_RGB as u64 != 0;
    if is_rgb {
        return;
    }
    let matrix = match space {
        color::Space::BT709 => ffi::SWS_CS_ITU709,
        color::Space::FCC => ffi::SWS_CS_FCC,
        color::Space::SMPTE240M => ffi::SWS_CS_SMPTE240M,
        color::Space::BT2020NCL | color::Space::BT2020CL => ffi::SWS_CS_BT2020,
        _ => ffi::SWS_CS_DEFAULT,
    };
    let full_range = range == color::Range::JPEG
        || matches!(
            format,
            Pixel::YUVJ420P | Pixel::YUVJ422P | Pixel::YUVJ444P | Pixel::YUVJ440P
        );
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
        ffi::sws_setColorspaceDetails(
            context,
            ffi::sws_getCoefficients(matrix),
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

    #[test]
    fn steady_timeline_has_no_drops_or_duplicates() {
        let times: Vec<f64> = (0..30).map(|i| i as f64 / 30.0).collect();
        let stats = analyse_timeline(&times);
        assert!((stats.median_interval.unwrap() - 1.0 / 30.0).abs() < 1e-12);
        assert_eq!(stats.dropped_frames, 0);
        assert_eq!(stats.same_time_frames, 0);
    }

    #[test]
    fn alternating_phone_intervals_give_the_true_rate() {
        // A 30 fps phone clip's pts in 1/90000 s: 2970, 3060, 2970, 2970, 3060, 2970, …
        let ticks = [
            0, 2970, 6030, 9000, 11970, 15030, 18000, 20970, 24030, 27000,
        ];
        let times: Vec<f64> = ticks.iter().map(|&t| t as f64 / 90_000.0).collect();
        let stats = analyse_timeline(&times);
        let fps = Timeline::Measured(stats.clone()).fps().unwrap();
        assert!((fps - 30.0).abs() < 1e-9, "{fps}");
        assert!((stats.median_interval.unwrap() - 2970.0 / 90_000.0).abs() < 1e-12);
        assert_eq!(stats.dropped_frames, 0);
    }

    #[test]
    fn gaps_count_the_frames_they_hide_and_repeats_count_as_duplicates() {
        // Frames 5 and 6 missing (one gap of 3 intervals), frame 10 missing, one repeated time.
        let mut times: Vec<f64> = (0..20)
            .filter(|i| ![5, 6, 10].contains(i))
            .map(|i| i as f64 * 0.04)
            .collect();
        times.insert(8, times[7]);
        let stats = analyse_timeline(&times);
        assert_eq!(stats.dropped_frames, 3);
        assert_eq!(stats.same_time_frames, 1);
        assert!((stats.median_interval.unwrap() - 0.04).abs() < 1e-12);
        assert!(analyse_timeline(&[0.0]).median_interval.is_none());
    }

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
}
