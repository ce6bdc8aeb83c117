//! Where clips and pictures live: a [`BlobStore`] with two implementations,
//!
//! - [`FolderBlobs`] (the default): `jobs/{id}/` under the data directory;
//! - [`S3Blobs`]: an S3-compatible object store shared by every process, under
//!   `PREFIX/jobs/{id}/`.
//!
//! The measurement reads a clip from a local file, and the pictures are drawn into a local
//! folder: a job is *checked out* into a [`WorkingCopy`] (the folder itself for
//! [`FolderBlobs`], a download into the data directory's scratch space for S3) and the
//! pictures are *checked in* when it finishes. Diagnostics documents are stored with the job
//! in the database, next to its result. Every method blocks.

use std::io;
use std::path::{Path, PathBuf};
use std::time::SystemTime;

use uuid::Uuid;

mod folder;
mod s3;

pub use folder::FolderBlobs;
pub use s3::{S3Blobs, S3Location};

/// A job's clip at a local path, and the folder the finished-job hooks write pictures into.
#[derive(Debug)]
pub struct WorkingCopy {
    pub dir: PathBuf,
    pub clip: PathBuf,
    /// A download, removed when the copy is dropped (the folder store's own files stay).
    temporary: bool,
}

impl WorkingCopy {
    /// The job's stored folder itself.
    pub fn in_place(dir: PathBuf, clip_file: &str) -> Self {
        let clip = dir.join(clip_file);
        Self {
            dir,
            clip,
            temporary: false,
        }
    }

    /// A scratch folder, removed with the copy.
    pub fn temporary(dir: PathBuf, clip_file: &str) -> Self {
        let clip = dir.join(clip_file);
        Self {
            dir,
            clip,
            temporary: true,
        }
    }
}

impl Drop for WorkingCopy {
    fn drop(&mut self) {
        if self.temporary
            && let Err(error) = std::fs::remove_dir_all(&self.dir)
            && error.kind() != io::ErrorKind::NotFound
        {
            tracing::warn!(%error, dir = %self.dir.display(), "could not remove a job's working copy");
        }
    }
}

/// A stored picture and a version tag that changes whenever its bytes do (for ETags).
#[derive(Debug, Clone, PartialEq)]
pub struct Artifact {
    pub bytes: Vec<u8>,
    pub version: String,
}

/// A job with stored objects, and when its newest object was written.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredJob {
    pub id: Uuid,
    pub modified: SystemTime,
}

/// See the module documentation.
pub trait BlobStore: Send + Sync {
    /// What it is, for logs (never a secret).
    fn describe(&self) -> String;
    /// Makes the fully received file at `received` job `id`'s clip, durably: once this returns,
    /// the job row may be committed.
    fn put_clip(&self, id: Uuid, clip_file: &str, received: &Path) -> io::Result<()>;
    /// The clip of job `id` at a local path, for its measurement.
    fn check_out(&self, id: Uuid, clip_file: &str) -> io::Result<WorkingCopy>;
    /// Stores the named files the hooks wrote into the copy's folder (missing ones are
    /// skipped: a picture that could not be drawn).
    fn check_in(&self, id: Uuid, copy: &WorkingCopy, artifacts: &[&str]) -> io::Result<()>;
    /// A stored picture; `None` when it was never drawn.
    fn read_artifact(&self, id: Uuid, name: &str) -> io::Result<Option<Artifact>>;
    /// Removes everything stored for job `id`.
    fn remove_job(&self, id: Uuid) -> io::Result<()>;
    /// Every job with stored objects.
    fn stored_jobs(&self) -> io::Result<Vec<StoredJob>>;
    /// Proves the store answers (for `/readyz`).
    fn check(&self) -> io::Result<()>;
}

/// Removes what no job refers to: objects of uploads whose job row was never committed (the
/// process stopped between storing the clip and the row). Only objects older than `grace`
/// are judged, so an upload between those two steps elsewhere is left alone. Returns how
/// many jobs' objects were removed.
pub fn remove_orphans(
    blobs: &dyn BlobStore,
    known_jobs: &std::collections::HashSet<Uuid>,
    grace: std::time::Duration,
) -> io::Result<usize> {
    let now = SystemTime::now();
    let mut removed = 0;
    for stored in blobs.stored_jobs()? {
        let age = now.duration_since(stored.modified).unwrap_or_default();
        if !known_jobs.contains(&stored.id) && age >= grace {
            blobs.remove_job(stored.id)?;
            removed += 1;
        }
    }
    Ok(removed)
}
