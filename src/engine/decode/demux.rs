//! Demuxing the video stream and feeding its packets to the decoder.

use ffmpeg::{Packet, frame};
use ffmpeg_next as ffmpeg;

use super::MAX_UNREADABLE_PACKETS;
use super::source::Source;
use crate::engine::error::EngineError;
use crate::engine::types::DecodeLimits;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Flow {
    Continue,
    Stop,
}

/// What demuxing (and decoding, until told to stop) the video stream found.
#[derive(Debug, Default)]
pub(super) struct Demuxed {
    /// Every video packet's pts, in file order.
    pub(super) packet_pts: Vec<Option<i64>>,
    pub(super) decoded: usize,
    /// Decoding stopped before the end (the caller had what it needed).
    pub(super) stopped_early: bool,
    pub(super) decode_errors: usize,
    pub(super) concealed_frames: usize,
    pub(super) unreadable_packets: usize,
    pub(super) read_error: Option<String>,
}

/// Demuxes the whole file, sending video packets to the decoder and decoded frames to
/// `on_frame` until it says stop; the rest of the file is only demuxed (for timestamps).
/// Enforces the frame-count and duration limits as packets arrive.
pub(super) fn drive(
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
