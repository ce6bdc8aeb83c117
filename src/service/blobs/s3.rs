//! [`BlobStore`] on an S3-compatible object store (AWS S3, MinIO, Ceph, moto…), through the
//! `object_store` crate. Objects: `PREFIX/jobs/{id}/{clip file | picture}`.
//!
//! `object_store` is async; this store keeps the blocking interface of [`BlobStore`] by running
//! each call on a small runtime of its own and waiting for it, so it works the same from
//! worker threads and from the API's blocking tasks.

use std::collections::HashMap;
use std::fs;
use std::future::Future;
use std::io::{self, Read as _, Write as _};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::SystemTime;

use futures_util::StreamExt;
use object_store::aws::{AmazonS3, AmazonS3Builder};
use object_store::path::Path as ObjectPath;
use object_store::{ObjectStore, PutPayload, WriteMultipart};
use uuid::Uuid;

use super::{Artifact, BlobStore, StoredJob, WorkingCopy};

/// `s3://bucket/prefix` and how to reach it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct S3Location {
    pub bucket: String,
    /// Without leading or trailing `/`; may be empty.
    pub prefix: String,
    /// A non-AWS server (`http://127.0.0.1:9000`); `None` takes `AWS_ENDPOINT_URL` or AWS.
    pub endpoint: Option<String>,
    /// `None` takes `AWS_REGION` / `AWS_DEFAULT_REGION`, else `us-east-1`.
    pub region: Option<String>,
}

impl S3Location {
    /// Parses `s3://bucket[/prefix]`.
    pub fn parse(url: &str) -> Result<Self, String> {
        let rest = url
            .strip_prefix("s3://")
            .ok_or_else(|| format!("{url:?} is not an s3://bucket/prefix address"))?;
        let (bucket, prefix) = rest.split_once('/').unwrap_or((rest, ""));
        let valid_bucket = (3..=63).contains(&bucket.len())
            && bucket
                .bytes()
                .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-' || b == b'.');
        if !valid_bucket {
            return Err(format!(
                "{bucket:?} is not a bucket name (3–63 lower-case letters, digits, '-' or '.')"
            ));
        }
        Ok(Self {
            bucket: bucket.to_owned(),
            prefix: prefix.trim_matches('/').to_owned(),
            endpoint: None,
            region: None,
        })
    }
}

/// Uploads above this go up in parts of this size (S3's parts are at least 5 MiB).
const PART_BYTES: usize = 8 << 20;

pub struct S3Blobs {
    store: Arc<AmazonS3>,
    location: S3Location,
    /// Where working copies are downloaded (`DATA/work`).
    scratch: PathBuf,
    /// Taken (and shut down without waiting) on drop, which may happen on an async thread.
    runtime: Option<tokio::runtime::Runtime>,
}

impl S3Blobs {
    /// Credentials come from the usual `AWS_*` environment variables.
    pub fn open(location: S3Location, scratch: PathBuf) -> io::Result<Self> {
        // `from_env` reads AWS_ENDPOINT_URL and AWS_REGION (us-east-1 without one); the flags,
        // which clap also fills from those variables, win.
        let mut builder = AmazonS3Builder::from_env().with_bucket_name(&location.bucket);
        if let Some(endpoint) = &location.endpoint {
            builder = builder
                .with_endpoint(endpoint)
                .with_allow_http(endpoint.starts_with("http://"));
        }
        if let Some(region) = &location.region {
            builder = builder.with_region(region);
        }
        let store = builder.build().map_err(io::Error::other)?;
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("spinrate-s3")
            .enable_all()
            .build()?;
        fs::create_dir_all(&scratch)?;
        Ok(Self {
            store: Arc::new(store),
            location,
            scratch,
            runtime: Some(runtime),
        })
    }

    /// Runs `call` on this store's runtime and waits for it.
    fn run<T: Send + 'static>(
        &self,
        call: impl Future<Output = Result<T, object_store::Error>> + Send + 'static,
    ) -> io::Result<T> {
        let (sender, receiver) = std::sync::mpsc::sync_channel(1);
        self.runtime
            .as_ref()
            .expect("the runtime lives until drop")
            .spawn(async move {
                let _ = sender.send(call.await);
            });
        let result = receiver
            .recv()
            .map_err(|_| io::Error::other("the object store call was dropped"))?;
        result.map_err(to_io)
    }

    fn jobs_prefix(&self) -> ObjectPath {
        if self.location.prefix.is_empty() {
            ObjectPath::from("jobs")
        } else {
            ObjectPath::from(format!("{}/jobs", self.location.prefix))
        }
    }

    fn object(&self, id: Uuid, name: &str) -> ObjectPath {
        self.jobs_prefix().child(id.to_string()).child(name)
    }

    fn put_file(&self, local: &Path, object: ObjectPath) -> io::Result<()> {
        let mut file = fs::File::open(local)?;
        let size = file.metadata()?.len();
        let store = Arc::clone(&self.store);
        if size <= PART_BYTES as u64 {
            let mut bytes = Vec::with_capacity(size as usize);
            file.read_to_end(&mut bytes)?;
            return self.run(async move {
                store
                    .put(&object, PutPayload::from(bytes))
                    .await
                    .map(|_| ())
            });
        }
        let upload = self.run(async move { store.put_multipart(&object).await })?;
        let mut writer = WriteMultipart::new_with_chunk_size(upload, PART_BYTES);
        let mut chunk = vec![0; PART_BYTES];
        loop {
            let read = file.read(&mut chunk)?;
            if read == 0 {
                break;
            }
            writer.write(&chunk[..read]);
            // Waits for parts in flight, so at most two parts are held in memory.
            writer = self.run(async move {
                writer.wait_for_capacity(2).await?;
                Ok(writer)
            })?;
        }
        self.run(async move { writer.finish().await.map(|_| ()) })
    }
}

impl Drop for S3Blobs {
    fn drop(&mut self) {
        if let Some(runtime) = self.runtime.take() {
            runtime.shutdown_background();
        }
    }
}

fn to_io(error: object_store::Error) -> io::Error {
    match error {
        object_store::Error::NotFound { .. } => io::Error::new(io::ErrorKind::NotFound, error),
        other => io::Error::other(other),
    }
}

impl BlobStore for S3Blobs {
    fn describe(&self) -> String {
        let endpoint = self.location.endpoint.as_deref().unwrap_or("AWS");
        format!(
            "S3 s3://{}/{} at {endpoint}",
            self.location.bucket, self.location.prefix
        )
    }

    /// A completed PUT is durable on S3; the local file is removed after it.
    fn put_clip(&self, id: Uuid, clip_file: &str, received: &Path) -> io::Result<()> {
        self.put_file(received, self.object(id, clip_file))?;
        fs::remove_file(received)
    }

    fn check_out(&self, id: Uuid, clip_file: &str) -> io::Result<WorkingCopy> {
        let dir = self
            .scratch
            .join(format!("{id}-{}", Uuid::now_v7().simple()));
        fs::create_dir(&dir)?;
        let copy = WorkingCopy::temporary(dir, clip_file);
        let store = Arc::clone(&self.store);
        let object = self.object(id, clip_file);
        let mut file = fs::File::create(&copy.clip)?;
        let mut stream = self.run(async move { Ok(store.get(&object).await?.into_stream()) })?;
        // Chunk by chunk, so a long clip is never held in memory whole.
        loop {
            let next = self.run(async move {
                let chunk = stream.next().await.transpose()?;
                Ok((chunk, stream))
            })?;
            let Some(chunk) = next.0 else { break };
            file.write_all(&chunk)?;
            stream = next.1;
        }
        file.sync_all()?;
        Ok(copy)
    }

    fn check_in(&self, id: Uuid, copy: &WorkingCopy, artifacts: &[&str]) -> io::Result<()> {
        for name in artifacts {
            let local = copy.dir.join(name);
            if local.exists() {
                self.put_file(&local, self.object(id, name))?;
            }
        }
        Ok(())
    }

    fn read_artifact(&self, id: Uuid, name: &str) -> io::Result<Option<Artifact>> {
        let store = Arc::clone(&self.store);
        let object = self.object(id, name);
        let fetched = self.run(async move {
            let result = store.get(&object).await?;
            let meta = result.meta.clone();
            Ok((result.bytes().await?, meta))
        });
        match fetched {
            Ok((bytes, meta)) => {
                let version = meta
                    .e_tag
                    .unwrap_or_else(|| format!("{}-{}", meta.size, meta.last_modified));
                Ok(Some(Artifact {
                    bytes: bytes.to_vec(),
                    version: version.trim_matches('"').to_owned(),
                }))
            }
            Err(error) if error.kind() == io::ErrorKind::NotFound => Ok(None),
            Err(error) => Err(error),
        }
    }

    fn remove_job(&self, id: Uuid) -> io::Result<()> {
        let store = Arc::clone(&self.store);
        let prefix = self.jobs_prefix().child(id.to_string());
        self.run(async move {
            let objects: Vec<_> = store.list(Some(&prefix)).collect().await;
            for object in objects {
                match store.delete(&object?.location).await {
                    Err(object_store::Error::NotFound { .. }) | Ok(()) => {}
                    Err(error) => return Err(error),
                }
            }
            Ok(())
        })
    }

    fn stored_jobs(&self) -> io::Result<Vec<StoredJob>> {
        let store = Arc::clone(&self.store);
        let prefix = self.jobs_prefix();
        let depth = prefix.parts().count();
        let objects = self.run(async move {
            let listed: Vec<_> = store.list(Some(&prefix)).collect().await;
            listed.into_iter().collect::<Result<Vec<_>, _>>()
        })?;
        let mut newest: HashMap<Uuid, SystemTime> = HashMap::new();
        for object in objects {
            let Some(id) = object
                .location
                .parts()
                .nth(depth)
                .and_then(|part| Uuid::parse_str(part.as_ref()).ok())
            else {
                continue; // not ours: leave it alone
            };
            let modified = SystemTime::from(object.last_modified);
            let entry = newest.entry(id).or_insert(modified);
            *entry = (*entry).max(modified);
        }
        Ok(newest
            .into_iter()
            .map(|(id, modified)| StoredJob { id, modified })
            .collect())
    }

    /// A listing of the prefix: proves the endpoint, the credentials and the bucket.
    fn check(&self) -> io::Result<()> {
        let store = Arc::clone(&self.store);
        let prefix = self.jobs_prefix();
        self.run(async move { store.list_with_delimiter(Some(&prefix)).await.map(|_| ()) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blob_store_addresses_name_a_bucket_and_an_optional_prefix() {
        let location = S3Location::parse("s3://spinrate-clips/prod/eu/").unwrap();
        assert_eq!(location.bucket, "spinrate-clips");
        assert_eq!(location.prefix, "prod/eu");
        assert_eq!(S3Location::parse("s3://clips").unwrap().prefix, "");
        assert!(S3Location::parse("https://clips").is_err());
        assert!(S3Location::parse("s3://Clips/x").is_err());
        assert!(S3Location::parse("s3://ab").is_err());
    }
}
