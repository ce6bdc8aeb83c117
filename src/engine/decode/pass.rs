//! One decoding pass: decoding on its own thread, timing each frame, converting it on the caller's.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;

use ffmpeg::frame;
use ffmpeg_next as ffmpeg;

use super::convert::{Plan, roi_rect};
use super::demux::{Flow, drive};
use super::source::{Source, display_size};
use super::timeline::{Timeline, analyse_timeline};
use super::{ClipReading, DecodeRequest, FrameSink, PreviewImage, Timing, Want, no_frame_error};
use crate::engine::error::EngineError;
use crate::engine::image::{Plane, REPEAT_MEAN_ABS_DIFF};
use crate::engine::types::{DecodeLimits, TimeWindow};

pub(super) enum Pass {
    Done(ClipReading),
    /// Timestamps turned out unusable; decode again timing frames by index.
    TimestampsBroken(String),
}

pub(super) fn decode_pass(
    mut source: Source,
    limits: &DecodeLimits,
    request: &DecodeRequest,
    timing: Timing,
    sink: &mut dyn FrameSink,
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
    // from when the caller drops them. The channel is short: while the sink works on a frame
    // the decoder gets a few frames ahead, then waits.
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
        sink,
        previous_gray: None,
        previous_taken: false,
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
                // The converter hangs up after an error, which it reports itself, or when the sink
                // has all it needs.
                Ok(match sender.send(decoded) {
                    Ok(()) => Flow::Continue,
                    Err(_) => Flow::Stop,
                })
            })
        });
        let mut conversion = Ok(Want::Take);
        for decoded in &receiver {
            conversion = converter.take(decoded);
            if !matches!(conversion, Ok(Want::Take | Want::Skip)) {
                // An error, or a sink with all it needs: the decoder stops decoding.
                failed.store(true, Ordering::Relaxed);
                break;
            }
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
    Ok(Pass::Done(ClipReading {
        info,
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

/// Per-frame timing of [`decode`](super::decode), on the thread that feeds the decoder:
/// timestamps, their sanity, and the window's end.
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

/// Per-frame conversion of [`decode`](super::decode), on the caller's thread: working frames and
/// duplicate detection, in decoding order.
struct Converter<'a> {
    request: &'a DecodeRequest,
    limits: &'a DecodeLimits,
    rotation: u32,
    plan: Option<Plan>,
    sink: &'a mut dyn FrameSink,
    /// Grey plane of the last frame converted, and whether that was the frame just before:
    /// only consecutive frames are compared for repeats.
    previous_gray: Option<Plane>,
    previous_taken: bool,
    pixel_duplicates: usize,
    preview: Option<PreviewImage>,
}

impl Converter<'_> {
    /// Converts one frame for the sink, if it wants it; says what the sink made of it.
    fn take(&mut self, mut decoded: Decoded) -> Result<Want, EngineError> {
        if self.plan.is_none() {
            let plan = Plan::new(&decoded.picture, self.rotation, self.request, self.limits)?;
            self.sink.readout(plan.readout());
            self.plan = Some(plan);
        }
        let want = if decoded.keep {
            self.sink.wants(decoded.t_s)?
        } else {
            Want::Skip
        };
        if want != Want::Take {
            self.previous_taken = false;
            return Ok(want);
        }
        let plan = self
            .plan
            .as_mut()
            .expect("the plan is made from the first frame");
        let frame = plan.convert(&mut decoded.picture, decoded.t_s)?;
        let previous = self.previous_gray.as_ref().filter(|_| self.previous_taken);
        if !decoded.same_time
            && previous.is_some_and(|prev| prev.mean_abs_diff(&frame.gray) < REPEAT_MEAN_ABS_DIFF)
        {
            self.pixel_duplicates += 1;
        }
        // Copied into the same buffer each frame: a fresh copy would fault in new pages.
        match &mut self.previous_gray {
            Some(prev) if prev.data.len() == frame.gray.data.len() => {
                prev.data.copy_from_slice(&frame.gray.data);
            }
            _ => self.previous_gray = Some(frame.gray.clone()),
        }
        self.previous_taken = true;
        if self.preview.is_none() {
            self.preview = Some(plan.preview());
        }
        self.sink.take(frame)?;
        Ok(Want::Take)
    }
}
