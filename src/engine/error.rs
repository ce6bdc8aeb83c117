//! The engine's one error enum. Each variant has a stable machine-readable code that the CLI
//! prints and the service maps to an HTTP status.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum EngineError {
    #[error("the file is empty")]
    EmptyFile,
    #[error("not a video: {0}")]
    NotAVideo(String),
    #[error("the file holds no video stream")]
    NoVideoStream,
    #[error("the video codec {0} cannot be decoded here")]
    UnsupportedCodec(String),
    #[error("the video is damaged or truncated: {0}")]
    CorruptVideo(String),
    #[error("the clip lasts {duration_s:.1} s, more than the limit of {limit_s:.1} s")]
    TooLong { duration_s: f64, limit_s: f64 },
    #[error("the clip has more than {limit} frames")]
    TooManyFrames { limit: usize },
    #[error("the picture is {width}×{height}, more than the limit of {limit} pixels")]
    TooManyPixels { width: u32, height: u32, limit: u64 },
    #[error("only {found} frames could be analysed; at least {needed} are needed")]
    TooFewFrames { found: usize, needed: usize },
    #[error("invalid option: {0}")]
    InvalidOptions(String),
    #[error("the tracker failed: {0}")]
    Tracker(String),
    /// The configured tracker cannot be set up (runtime library or model missing or unusable).
    #[error("the tracker is not available: {0}")]
    TrackerUnavailable(String),
    #[error("the measurement was canceled")]
    Canceled,
    #[error("I/O error: {0}")]
    Io(#[from] std::io::Error),
}

impl EngineError {
    /// Stable code for machines (CLI stderr, API error bodies, metrics labels).
    pub fn code(&self) -> &'static str {
        match self {
            Self::EmptyFile => "empty_file",
            Self::NotAVideo(_) => "not_a_video",
            Self::NoVideoStream => "no_video_stream",
            Self::UnsupportedCodec(_) => "unsupported_codec",
            Self::CorruptVideo(_) => "corrupt_video",
            Self::TooLong { .. } => "clip_too_long",
            Self::TooManyFrames { .. } => "too_many_frames",
            Self::TooManyPixels { .. } => "too_many_pixels",
            Self::TooFewFrames { .. } => "too_few_frames",
            Self::InvalidOptions(_) => "invalid_options",
            Self::Tracker(_) => "tracker_failed",
            Self::TrackerUnavailable(_) => "tracker_unavailable",
            Self::Canceled => "canceled",
            Self::Io(_) => "io_error",
        }
    }

    /// True when the input (clip or options) is at fault rather than the machine.
    pub fn is_bad_input(&self) -> bool {
        !matches!(
            self,
            Self::Tracker(_) | Self::TrackerUnavailable(_) | Self::Canceled | Self::Io(_)
        )
    }
}
