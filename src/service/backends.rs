//! Which job store and blob store a process uses: SQLite and the data directory (one process,
//! the default), or PostgreSQL and an S3-compatible store shared by many API and worker
//! processes (`--database-url` with `--blob-store`).

use std::sync::Arc;
use std::time::Duration;

use super::blobs::{BlobStore, FolderBlobs, S3Blobs, S3Location};
use super::files::DataDir;
use super::store::{JobStore, PostgresStore, SqliteStore, StoreError};

/// The flags that choose the backends, shared by `serve`, `worker` and `keys`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct BackendArgs {
    /// A PostgreSQL database shared by every API and worker process
    /// (`postgres://user:password@host:port/database`); needs --blob-store. Without it, SQLite
    /// in --data-dir, for this process alone.
    #[arg(long, env = "SPINRATE_DATABASE_URL", requires = "blob_store")]
    pub database_url: Option<String>,

    /// An S3-compatible bucket for clips and pictures (`s3://bucket/prefix`); needs
    /// --database-url. Credentials come from AWS_ACCESS_KEY_ID and AWS_SECRET_ACCESS_KEY.
    #[arg(long, env = "SPINRATE_BLOB_STORE", requires = "database_url")]
    pub blob_store: Option<String>,

    /// The S3 server, for stores other than AWS (MinIO, Ceph…): `http://host:9000`.
    #[arg(long, env = "AWS_ENDPOINT_URL")]
    pub s3_endpoint: Option<String>,

    /// The S3 region [default: AWS_REGION, else us-east-1].
    #[arg(long, env = "AWS_REGION")]
    pub s3_region: Option<String>,

    /// How long a worker's claim on a job lasts without renewal, in seconds. Workers renew it
    /// every third of this; a job whose worker died runs again elsewhere once it lapses.
    #[arg(long, env = "SPINRATE_LEASE_SECS", default_value_t = DEFAULT_LEASE_SECS)]
    pub lease_secs: f64,

    /// Age after which a stored clip with no job is removed (an upload whose process stopped
    /// between storing the clip and the job), in seconds.
    #[arg(long, env = "SPINRATE_ORPHAN_GRACE_SECS", default_value_t = DEFAULT_ORPHAN_GRACE_SECS)]
    pub orphan_grace_secs: f64,
}

const DEFAULT_LEASE_SECS: f64 = 30.0;
const DEFAULT_ORPHAN_GRACE_SECS: f64 = 900.0;

/// The validated [`BackendArgs`].
#[derive(Debug, Clone, PartialEq)]
pub enum Backend {
    /// SQLite and the folder blob store, both in the data directory.
    Local,
    Shared {
        database_url: String,
        blobs: S3Location,
    },
}

/// Leases and clean-up, for [`Backend::Shared`] (the local backend's one process recovers
/// everything at start).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leases {
    pub lease: Duration,
    pub orphan_grace: Duration,
}

impl Default for Leases {
    fn default() -> Self {
        Self {
            lease: Duration::from_secs_f64(DEFAULT_LEASE_SECS),
            orphan_grace: Duration::from_secs_f64(DEFAULT_ORPHAN_GRACE_SECS),
        }
    }
}

impl BackendArgs {
    pub fn parse(self) -> Result<(Backend, Leases), String> {
        let leases = Leases {
            lease: positive_seconds(self.lease_secs, "lease-secs")?,
            orphan_grace: positive_seconds(self.orphan_grace_secs, "orphan-grace-secs")?,
        };
        let backend = match (self.database_url, self.blob_store) {
            (None, None) => Backend::Local,
            (Some(database_url), Some(blob_store)) => {
                if !database_url.starts_with("postgres://")
                    && !database_url.starts_with("postgresql://")
                {
                    return Err(format!(
                        "--database-url must be a postgres:// address, not {database_url:?}"
                    ));
                }
                let mut blobs = S3Location::parse(&blob_store)
                    .map_err(|message| format!("--blob-store: {message}"))?;
                blobs.endpoint = self.s3_endpoint;
                blobs.region = self.s3_region;
                Backend::Shared {
                    database_url,
                    blobs,
                }
            }
            _ => {
                return Err(
                    "--database-url and --blob-store go together: processes that share a \
                     database must share where the clips are"
                        .into(),
                );
            }
        };
        Ok((backend, leases))
    }
}

fn positive_seconds(value: f64, flag: &str) -> Result<Duration, String> {
    if value.is_finite() && (1.0..=86_400.0).contains(&value) {
        Ok(Duration::from_secs_f64(value))
    } else {
        Err(format!("--{flag} {value} must be 1 to 86400 seconds"))
    }
}

/// The opened stores.
#[derive(Clone)]
pub struct Backends {
    pub store: Arc<dyn JobStore>,
    pub blobs: Arc<dyn BlobStore>,
    /// True when this process alone uses the store (SQLite): every running job it finds at
    /// start was left by a stopped process.
    pub exclusive: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("blob store: {0}")]
    Blobs(std::io::Error),
}

impl Backends {
    /// Opens the stores (applying database migrations); `data` is the process's data
    /// directory, already locked.
    pub fn open(backend: &Backend, data: &DataDir) -> Result<Self, BackendError> {
        match backend {
            Backend::Local => Ok(Self {
                store: Arc::new(SqliteStore::open(&data.database())?),
                blobs: Arc::new(FolderBlobs::open(data.jobs()).map_err(BackendError::Blobs)?),
                exclusive: true,
            }),
            Backend::Shared {
                database_url,
                blobs,
            } => {
                let store = PostgresStore::open(database_url)?;
                let blobs =
                    S3Blobs::open(blobs.clone(), data.work()).map_err(BackendError::Blobs)?;
                Ok(Self {
                    store: Arc::new(store),
                    blobs: Arc::new(blobs),
                    exclusive: false,
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(database_url: Option<&str>, blob_store: Option<&str>) -> BackendArgs {
        BackendArgs {
            database_url: database_url.map(str::to_owned),
            blob_store: blob_store.map(str::to_owned),
            lease_secs: DEFAULT_LEASE_SECS,
            orphan_grace_secs: DEFAULT_ORPHAN_GRACE_SECS,
            ..BackendArgs::default()
        }
    }

    #[test]
    fn a_shared_database_needs_a_shared_blob_store_and_both_are_checked() {
        assert_eq!(args(None, None).parse().unwrap().0, Backend::Local);
        let (shared, leases) = args(Some("postgres://app@db/spinrate"), Some("s3://clips/prod"))
            .parse()
            .unwrap();
        assert!(matches!(shared, Backend::Shared { ref blobs, .. } if blobs.prefix == "prod"));
        assert_eq!(leases, Leases::default());
        assert!(args(Some("postgres://db/x"), None).parse().is_err());
        assert!(args(None, Some("s3://clips")).parse().is_err());
        assert!(
            args(Some("mysql://db/x"), Some("s3://clips"))
                .parse()
                .is_err()
        );
        let short_lease = BackendArgs {
            lease_secs: 0.1,
            ..args(None, None)
        };
        assert!(short_lease.parse().is_err());
    }
}
