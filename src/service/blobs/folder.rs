//! [`BlobStore`] in the data directory: `jobs/{id}/` holds the clip and the pictures.

use std::fs::{self, File};
use std::io;
use std::path::{Path, PathBuf};
use std::time::UNIX_EPOCH;

use uuid::Uuid;

use super::{Artifact, BlobStore, StoredJob, WorkingCopy};

pub struct FolderBlobs {
    /// `DATA/jobs`.
    jobs: PathBuf,
}

impl FolderBlobs {
    /// Uses (creating it if needed) the folder `jobs` of one job directory per job.
    pub fn open(jobs: PathBuf) -> io::Result<Self> {
        fs::create_dir_all(&jobs)?;
        Ok(Self { jobs })
    }

    /// Where a job's clip and pictures live.
    pub fn job_dir(&self, id: Uuid) -> PathBuf {
        self.jobs.join(id.to_string())
    }
}

impl BlobStore for FolderBlobs {
    fn describe(&self) -> String {
        format!("folder {}", self.jobs.display())
    }

    /// Moves the upload into a new job directory and flushes file and directory entries.
    fn put_clip(&self, id: Uuid, clip_file: &str, received: &Path) -> io::Result<()> {
        let dir = self.job_dir(id);
        fs::create_dir(&dir)?;
        let stored = (|| {
            fs::rename(received, dir.join(clip_file))?;
            sync_dir(&dir)?;
            sync_dir(&self.jobs)
        })();
        if stored.is_err() {
            let _ = fs::remove_dir_all(&dir);
        }
        stored
    }

    fn check_out(&self, id: Uuid, clip_file: &str) -> io::Result<WorkingCopy> {
        Ok(WorkingCopy::in_place(self.job_dir(id), clip_file))
    }

    /// The hooks drew straight into the job's folder.
    fn check_in(&self, _id: Uuid, _copy: &WorkingCopy, _artifacts: &[&str]) -> io::Result<()> {
        Ok(())
    }

    fn read_artifact(&self, id: Uuid, name: &str) -> io::Result<Option<Artifact>> {
        let path = self.job_dir(id).join(name);
        let bytes = match fs::read(&path) {
            Ok(bytes) => bytes,
            Err(error) if error.kind() == io::ErrorKind::NotFound => return Ok(None),
            Err(error) => return Err(error),
        };
        let modified = fs::metadata(&path)?
            .modified()
            .ok()
            .and_then(|t| t.duration_since(UNIX_EPOCH).ok())
            .map_or(0, |d| d.as_nanos());
        let version = format!("{}-{modified:x}", bytes.len());
        Ok(Some(Artifact { bytes, version }))
    }

    fn remove_job(&self, id: Uuid) -> io::Result<()> {
        match fs::remove_dir_all(self.job_dir(id)) {
            Err(error) if error.kind() != io::ErrorKind::NotFound => Err(error),
            _ => Ok(()),
        }
    }

    fn stored_jobs(&self) -> io::Result<Vec<StoredJob>> {
        let mut jobs = Vec::new();
        for entry in fs::read_dir(&self.jobs)? {
            let entry = entry?;
            let name = entry.file_name();
            let Some(id) = name.to_str().and_then(|n| Uuid::parse_str(n).ok()) else {
                continue; // not ours: leave it alone
            };
            let metadata = entry.metadata()?;
            if metadata.is_dir() {
                jobs.push(StoredJob {
                    id,
                    modified: metadata.modified()?,
                });
            }
        }
        Ok(jobs)
    }

    fn check(&self) -> io::Result<()> {
        fs::metadata(&self.jobs).map(|_| ())
    }
}

fn sync_dir(dir: &Path) -> io::Result<()> {
    File::open(dir)?.sync_all()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;
    use std::time::Duration;

    #[test]
    fn a_clip_is_stored_checked_out_in_place_and_orphans_are_removed() {
        let root = tempfile::tempdir().unwrap();
        let blobs = FolderBlobs::open(root.path().join("jobs")).unwrap();
        let kept = Uuid::now_v7();
        let orphan = Uuid::now_v7();
        let received = root.path().join("received");
        fs::write(&received, b"clip").unwrap();
        blobs.put_clip(kept, "clip.mp4", &received).unwrap();
        assert!(!received.exists());
        fs::create_dir(blobs.job_dir(orphan)).unwrap();

        let copy = blobs.check_out(kept, "clip.mp4").unwrap();
        assert_eq!(fs::read(&copy.clip).unwrap(), b"clip");
        fs::write(copy.dir.join("plot.png"), b"png").unwrap();
        blobs
            .check_in(kept, &copy, &["plot.png", "overlay.png"])
            .unwrap();
        drop(copy);
        let plot = blobs.read_artifact(kept, "plot.png").unwrap().unwrap();
        assert_eq!(plot.bytes, b"png");
        assert!(blobs.read_artifact(kept, "overlay.png").unwrap().is_none());

        let removed =
            super::super::remove_orphans(&blobs, &HashSet::from([kept]), Duration::ZERO).unwrap();
        assert_eq!(removed, 1);
        assert!(blobs.job_dir(kept).join("clip.mp4").exists());
        assert!(!blobs.job_dir(orphan).exists());
    }
}
