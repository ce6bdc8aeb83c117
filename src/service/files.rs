//! The data directory's layout and the file moves that make an upload durable.
//!
//! ```text
//! DATA/spinrate.lock      held (flock) by the one process serving this folder
//! DATA/spinrate.db        SQLite (plus -wal, -shm)
//! DATA/tmp/               uploads being received; emptied at start-up
//! DATA/work/              working copies of clips from a shared blob store; emptied at start-up
//! DATA/jobs/{id}/         one directory per job (the folder blob store): the clip, and the
//!                         pictures drawn when it finishes
//! ```

use std::fs::{self, File};
use std::io::{self, Read as _, Seek as _, Write as _};
use std::os::fd::AsRawFd as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;

#[derive(Debug, Clone)]
pub struct DataDir {
    root: PathBuf,
    /// The open lock file: the folder stays this process's while any clone lives.
    _lock: Arc<File>,
}

/// Free space kept for the database, results and pictures of jobs already accepted.
const STORAGE_RESERVE: u64 = 64 << 20;

/// Why a data directory could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    #[error(
        "it is in use by another spinrate process{}; stop that one or give another --data-dir",
        holder.map(|pid| format!(" (pid {pid})")).unwrap_or_default()
    )]
    InUse { holder: Option<u32> },
    #[error(transparent)]
    Io(#[from] io::Error),
}

impl DataDir {
    /// Takes the folder's lock, then creates the directory tree if needed. Nothing inside is
    /// touched before the lock is held: a second process on the same folder (even one that
    /// would then fail to get its port) must not recover, clean up or serve another's jobs.
    pub fn open(root: &Path) -> Result<Self, OpenError> {
        fs::create_dir_all(root)?;
        let lock = lock_folder(&root.join("spinrate.lock"))?;
        let dir = Self {
            root: root.to_owned(),
            _lock: Arc::new(lock),
        };
        fs::create_dir_all(dir.tmp())?;
        fs::create_dir_all(dir.work())?;
        Ok(dir)
    }

    /// Bytes free for this process on the folder's file system.
    pub fn free_bytes(&self) -> io::Result<u64> {
        let path = std::ffi::CString::new(self.root.as_os_str().as_encoded_bytes())
            .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, "a NUL in the path"))?;
        // SAFETY: statvfs fills the zeroed struct it is given for a NUL-terminated path.
        let mut stats: libc::statvfs = unsafe { std::mem::zeroed() };
        if unsafe { libc::statvfs(path.as_ptr(), &mut stats) } != 0 {
            return Err(io::Error::last_os_error());
        }
        Ok(stats.f_bavail.saturating_mul(stats.f_frsize))
    }

    /// Whether the disk is too full to take uploads or store results: then uploads get 503
    /// `storage_full`, `/readyz` says not ready and workers wait before starting a job.
    pub fn storage_low(&self) -> bool {
        self.lacks_room_for(0)
    }

    /// Whether `bytes` more would leave less than the reserve accepted jobs need.
    pub fn lacks_room_for(&self, bytes: u64) -> bool {
        self.free_bytes()
            .is_ok_and(|free| free < bytes.saturating_add(STORAGE_RESERVE))
    }

    pub fn database(&self) -> PathBuf {
        self.root.join("spinrate.db")
    }

    pub fn tmp(&self) -> PathBuf {
        self.root.join("tmp")
    }

    /// Where working copies of clips from a shared blob store are downloaded.
    pub fn work(&self) -> PathBuf {
        self.root.join("work")
    }

    /// The folder blob store's root.
    pub fn jobs(&self) -> PathBuf {
        self.root.join("jobs")
    }

    /// Start-up cleanup of what a stopped process left half-way: partial uploads and working
    /// copies. Returns how many entries were removed.
    pub fn remove_leftovers(&self) -> io::Result<usize> {
        let mut removed = 0;
        for folder in [self.tmp(), self.work()] {
            for entry in fs::read_dir(folder)? {
                let path = entry?.path();
                if path.is_dir() {
                    fs::remove_dir_all(&path)?;
                } else {
                    fs::remove_file(&path)?;
                }
                removed += 1;
            }
        }
        Ok(removed)
    }
}

/// An exclusive `flock` on `path`, which then holds this process's id (for the message a
/// second process prints). The kernel drops the lock when the process ends, however it ends.
fn lock_folder(path: &Path) -> Result<File, OpenError> {
    let mut file = fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)?;
    // SAFETY: flock on a descriptor this function owns; no memory is passed.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        let error = io::Error::last_os_error();
        if error.kind() != io::ErrorKind::WouldBlock {
            return Err(error.into());
        }
        let mut holder = String::new();
        let _ = file.read_to_string(&mut holder);
        return Err(OpenError::InUse {
            holder: holder.trim().parse().ok(),
        });
    }
    file.set_len(0)?;
    file.rewind()?;
    writeln!(file, "{}", std::process::id())?;
    Ok(file)
}

/// A file being received in `tmp/`; removed when dropped unless handed on.
#[derive(Debug)]
pub struct TempFile {
    path: Option<PathBuf>,
}

impl TempFile {
    pub fn new(path: PathBuf) -> Self {
        Self { path: Some(path) }
    }

    pub fn path(&self) -> &Path {
        self.path
            .as_deref()
            .expect("a temp file has a path until handed on")
    }

    /// Gives up ownership: the caller has moved the file elsewhere.
    pub fn release(mut self) -> PathBuf {
        self.path.take().expect("a temp file is released once")
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        if let Some(path) = self.path.take()
            && let Err(error) = fs::remove_file(&path)
            && error.kind() != io::ErrorKind::NotFound
        {
            tracing::warn!(%error, path = %path.display(), "could not remove a temp upload");
        }
    }
}

/// The extension kept from an uploaded file name when it looks like one (`mp4`, `mov`…), so
/// the stored clip is recognisable; the decoder itself reads the content, not the name.
pub fn clip_file_name(upload_name: Option<&str>) -> String {
    let extension = upload_name
        .and_then(|name| Path::new(name).extension())
        .and_then(|ext| ext.to_str())
        .map(str::to_ascii_lowercase)
        .filter(|ext| {
            (1..=5).contains(&ext.len()) && ext.bytes().all(|b| b.is_ascii_alphanumeric())
        });
    match extension {
        Some(ext) => format!("clip.{ext}"),
        None => "clip".to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clip_names_keep_only_plain_extensions() {
        assert_eq!(clip_file_name(Some("Spin.MOV")), "clip.mov");
        assert_eq!(clip_file_name(Some("../../etc/passwd")), "clip");
        assert_eq!(clip_file_name(Some("a.tar.gz")), "clip.gz");
        assert_eq!(clip_file_name(Some("x.m p4")), "clip");
        assert_eq!(clip_file_name(None), "clip");
    }

    #[test]
    fn partial_uploads_and_working_copies_are_left_overs() {
        let root = tempfile::tempdir().unwrap();
        let data = DataDir::open(root.path()).unwrap();
        fs::write(data.tmp().join("partial.upload"), b"x").unwrap();
        fs::create_dir(data.work().join("job")).unwrap();
        fs::create_dir_all(data.jobs().join("kept")).unwrap();
        assert_eq!(data.remove_leftovers().unwrap(), 2);
        assert_eq!(fs::read_dir(data.tmp()).unwrap().count(), 0);
        assert_eq!(fs::read_dir(data.work()).unwrap().count(), 0);
        assert!(data.jobs().join("kept").exists());
    }

    #[test]
    fn a_second_opening_of_a_locked_folder_is_refused_until_the_first_is_dropped() {
        let root = tempfile::tempdir().unwrap();
        let first = DataDir::open(root.path()).unwrap();
        let clone = first.clone();
        fs::write(first.tmp().join("partial.upload"), b"x").unwrap();
        match DataDir::open(root.path()) {
            Err(OpenError::InUse { holder }) => assert_eq!(holder, Some(std::process::id())),
            other => panic!("expected InUse, got {other:?}"),
        }
        assert!(first.tmp().join("partial.upload").exists());
        drop(first);
        assert!(matches!(
            DataDir::open(root.path()),
            Err(OpenError::InUse { .. })
        ));
        drop(clone);
        DataDir::open(root.path()).expect("the lock goes with the last clone");
    }
}
