//! Opening a clip and reading its facts: the chosen video stream, its decoder, limits, damage.

use std::ffi::c_int;
use std::io::Read;
use std::path::Path;

use ffmpeg::format::stream::Disposition;
use ffmpeg::{Rational, codec, ffi, format, media};
use ffmpeg_next as ffmpeg;

use super::demux::Demuxed;
use super::timeline::Timeline;
use super::{DECODE_THREADS, MIN_DECODABLE_SHARE, init_ffmpeg};
use crate::engine::error::EngineError;
use crate::engine::types::{ClipInfo, DecodeLimits};

/// An opened clip: its demuxer, the chosen video stream's facts and an opened decoder.
pub(super) struct Source {
    pub(super) input: format::context::Input,
    pub(super) stream_index: usize,
    pub(super) time_base: Rational,
    pub(super) decoder: ffmpeg::decoder::Video,
    container: String,
    codec: String,
    /// Clockwise degrees a viewer sees the coded picture turned by: 0, 90, 180 or 270.
    pub(super) rotation: u32,
    /// The stream's average frame rate, when it declares one.
    nominal_fps: Option<f64>,
    /// Average frame rate, else the base rate: only for timing by frame index.
    pub(super) declared_rate: Option<f64>,
    /// The video stream's own duration, when the container records one.
    stream_duration_s: Option<f64>,
    /// The video stream's duration, else the whole file's (which may include longer audio).
    container_duration_s: Option<f64>,
    /// Frame count from the container's index (MP4 and MOV have one).
    indexed_frames: Option<usize>,
    /// False for raw elementary streams, whose "timestamps" the demuxer makes up.
    pub(super) has_timestamps: bool,
    /// Coded picture size from the stream parameters (0 when unknown).
    pub(super) coded_size: (u32, u32),
}

impl Source {
    pub(super) fn open(path: &Path, limits: &DecodeLimits) -> Result<Self, EngineError> {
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

    pub(super) fn check_pixels(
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
    pub(super) fn packet_timeline(&self, packet_pts: &[Option<i64>]) -> Option<Vec<f64>> {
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
    pub(super) fn assess_damage(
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

    pub(super) fn clip_info(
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

pub(super) fn display_size(width: u32, height: u32, rotation: u32) -> (u32, u32) {
    if rotation % 180 == 90 {
        (height, width)
    } else {
        (width, height)
    }
}
