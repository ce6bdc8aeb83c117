//! Receiving `POST /v1/jobs` forms: the `video` part is streamed chunk by chunk into a file in
//! `tmp/` (never held in memory), counted against the size limit and fingerprinted for
//! idempotent retries; the small `metadata` part is read and validated.

use std::path::Path;
use std::time::{Duration, Instant};

use axum::extract::Multipart;
use axum::extract::multipart::{Field, MultipartError};
use axum::http::StatusCode;
use tokio::io::AsyncWriteExt;
use uuid::Uuid;

use super::error::ApiError;
use super::files::TempFile;
use super::metadata::{JobMetadata, MAX_METADATA_BYTES};

/// Room for the metadata part, part headers and boundaries on top of the video limit.
pub const MULTIPART_OVERHEAD: u64 = 1024 * 1024;
/// After the video passes the limit the rest of the body is still read (and dropped) up to
/// this much, so the client gets the 413 rather than a reset connection.
pub const DRAIN_ALLOWANCE: u64 = 16 * 1024 * 1024;
pub(super) const DRAIN_TIME: Duration = Duration::from_secs(10);

/// A fully received upload.
pub struct Upload {
    pub clip: TempFile,
    pub bytes: u64,
    pub filename: Option<String>,
    pub metadata: JobMetadata,
    /// Identifies the request's content: the same clip and metadata give the same value.
    pub fingerprint: String,
}

/// The body limit for the upload route, given the video limit.
pub fn body_limit(max_video_bytes: u64) -> u64 {
    max_video_bytes
        .saturating_add(MULTIPART_OVERHEAD)
        .saturating_add(DRAIN_ALLOWANCE)
}

pub async fn receive(
    mut multipart: Multipart,
    tmp_dir: &Path,
    max_video_bytes: u64,
    idle_limit: Duration,
) -> Result<Upload, ApiError> {
    let multipart_error = |error| multipart_error(error, max_video_bytes, idle_limit);
    let mut clip: Option<(TempFile, u64, Option<String>, u64)> = None;
    let mut metadata_text: Option<Vec<u8>> = None;
    while let Some(mut field) = multipart.next_field().await.map_err(multipart_error)? {
        let name = field.name().unwrap_or_default().to_owned();
        match name.as_str() {
            "video" => {
                if clip.is_some() {
                    return Err(ApiError::DuplicatePart(name));
                }
                let filename = field.file_name().map(str::to_owned);
                let temp = TempFile::new(tmp_dir.join(format!("{}.upload", Uuid::now_v7())));
                match stream_to_file(&mut field, temp.path(), max_video_bytes, &multipart_error)
                    .await?
                {
                    Streamed::Complete { bytes, hash } => {
                        clip = Some((temp, bytes, filename, hash));
                    }
                    Streamed::TooLarge => {
                        drop(temp);
                        drain_field(&mut field).await;
                        drop(field);
                        drain_rest(&mut multipart).await;
                        return Err(ApiError::UploadTooLarge {
                            limit: max_video_bytes,
                        });
                    }
                }
            }
            "metadata" => {
                if metadata_text.is_some() {
                    return Err(ApiError::DuplicatePart(name));
                }
                let mut text = Vec::new();
                while let Some(chunk) = field.chunk().await.map_err(multipart_error)? {
                    if text.len() + chunk.len() > MAX_METADATA_BYTES {
                        drain_field(&mut field).await;
                        drop(field);
                        drain_rest(&mut multipart).await;
                        return Err(ApiError::MetadataTooLarge {
                            limit: MAX_METADATA_BYTES,
                        });
                    }
                    text.extend_from_slice(&chunk);
                }
                metadata_text = Some(text);
            }
            _ => return Err(ApiError::UnexpectedPart(name)),
        }
    }
    let Some((clip, bytes, filename, video_hash)) = clip else {
        return Err(ApiError::MissingVideo);
    };
    let metadata = match &metadata_text {
        Some(text) => JobMetadata::parse(text)?,
        None => JobMetadata::default(),
    };
    let mut metadata_hash = Fnv64::default();
    metadata_hash.write(metadata.to_json().to_string().as_bytes());
    Ok(Upload {
        clip,
        bytes,
        filename,
        metadata,
        fingerprint: format!("{video_hash:016x}-{bytes}-{:016x}", metadata_hash.0),
    })
}

enum Streamed {
    Complete { bytes: u64, hash: u64 },
    TooLarge,
}

async fn stream_to_file(
    field: &mut Field<'_>,
    path: &Path,
    max_video_bytes: u64,
    multipart_error: &impl Fn(MultipartError) -> ApiError,
) -> Result<Streamed, ApiError> {
    let io_error = |e: std::io::Error| ApiError::from_io("writing an upload", &e);
    let mut file = tokio::fs::File::create(path).await.map_err(io_error)?;
    let mut bytes = 0u64;
    let mut hash = Fnv64::default();
    while let Some(chunk) = field.chunk().await.map_err(multipart_error)? {
        bytes += chunk.len() as u64;
        if bytes > max_video_bytes {
            return Ok(Streamed::TooLarge);
        }
        hash.write(&chunk);
        file.write_all(&chunk).await.map_err(io_error)?;
    }
    file.flush().await.map_err(io_error)?;
    // Durable before the job that points at it is acknowledged.
    file.sync_all().await.map_err(io_error)?;
    Ok(Streamed::Complete {
        bytes,
        hash: hash.0,
    })
}

/// Reads and drops the rest of a part; the route's body limit and a time cap bound it.
async fn drain_field(field: &mut Field<'_>) {
    let started = Instant::now();
    while started.elapsed() < DRAIN_TIME {
        match field.chunk().await {
            Ok(Some(_)) => {}
            _ => break,
        }
    }
}

/// Reads and drops the remaining parts, so the client gets the error response rather than a
/// reset connection.
async fn drain_rest(multipart: &mut Multipart) {
    let started = Instant::now();
    while started.elapsed() < DRAIN_TIME {
        let Ok(Some(mut next)) = multipart.next_field().await else {
            return;
        };
        drain_field(&mut next).await;
    }
}

fn multipart_error(error: MultipartError, max_video_bytes: u64, idle_limit: Duration) -> ApiError {
    if error.status() == StatusCode::PAYLOAD_TOO_LARGE {
        // The body limit is above the video limit, so it is the video that is too large.
        ApiError::UploadTooLarge {
            limit: max_video_bytes,
        }
    } else if is_body_timeout(&error) {
        ApiError::BodyTimeout(idle_limit)
    } else {
        ApiError::BadMultipart(error.body_text())
    }
}

/// The body stalled past the idle limit (tower-http's body timeout, somewhere in the chain of
/// causes).
fn is_body_timeout(error: &MultipartError) -> bool {
    let mut cause: Option<&(dyn std::error::Error + 'static)> = Some(error);
    while let Some(current) = cause {
        if current.is::<tower_http::timeout::TimeoutError>() {
            return true;
        }
        cause = current.source();
    }
    false
}

/// FNV-1a, 64 bits: a fixed, dependency-free hash for telling retried uploads from different
/// ones (not a defence against a client forging collisions with its own key).
#[derive(Clone, Copy)]
struct Fnv64(u64);

impl Default for Fnv64 {
    fn default() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv64 {
    fn write(&mut self, bytes: &[u8]) {
        for byte in bytes {
            self.0 ^= u64::from(*byte);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv_matches_the_published_test_vectors() {
        let hash = |text: &[u8]| {
            let mut h = Fnv64::default();
            h.write(text);
            h.0
        };
        assert_eq!(hash(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(hash(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(hash(b"foobar"), 0x8594_4171_f739_67e8);
    }
}
