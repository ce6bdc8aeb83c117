//! The series past the excerpt followed on a thread of its own: the intake hands it each
//! frame it wants over a short channel and goes back to decoding, while the frame's spectra
//! are taken and segments solved. The channel is short, so a follower that falls behind holds
//! the decoding back rather than letting frames pile up.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, SyncSender};
use std::thread::{Scope, ScopedJoinHandle};
use std::time::Instant;

use super::continuation::Continuation;
use super::ms;
use crate::engine::image::Frame;

/// Frames waiting for the follower at most.
const WAITING_FRAMES: usize = 4;

pub(super) struct Follower<'scope> {
    frames: SyncSender<Frame>,
    worker: ScopedJoinHandle<'scope, (Continuation, f64)>,
    /// Frames closer than this to the last one handed over are not wanted.
    min_spacing_s: f64,
    last_s: f64,
    /// Set once the speed can no longer be followed: later frames are not wanted.
    lost: Arc<AtomicBool>,
}

impl<'scope> Follower<'scope> {
    pub fn start(scope: &'scope Scope<'scope, '_>, mut continuation: Continuation) -> Self {
        let (min_spacing_s, last_s) = (continuation.min_spacing_s(), continuation.last_s());
        let (frames, received) = mpsc::sync_channel::<Frame>(WAITING_FRAMES);
        let lost = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&lost);
        let span = tracing::Span::current();
        let worker = scope.spawn(move || {
            let _entered = span.enter();
            let mut busy_ms = 0.0;
            for frame in received {
                let started = Instant::now();
                continuation.push(&frame);
                busy_ms += ms(started);
                if continuation.is_lost() {
                    flag.store(true, Ordering::Relaxed);
                }
            }
            (continuation, busy_ms)
        });
        Self {
            frames,
            worker,
            min_spacing_s,
            last_s,
            lost,
        }
    }

    /// Whether the frame at `t_s` is worth converting.
    pub fn wants(&self, t_s: f64) -> bool {
        !self.lost.load(Ordering::Relaxed) && t_s - self.last_s >= self.min_spacing_s
    }

    /// Hands a frame over, waiting while the follower is behind.
    pub fn push(&mut self, frame: Frame) {
        self.last_s = frame.t_s;
        // The worker only stops when the channel closes, so a send cannot fail but by its
        // panic, which `finish` passes on.
        let _ = self.frames.send(frame);
    }

    /// The continuation with every frame handed over folded in, and the time (ms) the
    /// follower spent on them.
    pub fn finish(self) -> (Continuation, f64) {
        drop(self.frames);
        self.worker
            .join()
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic))
    }
}
