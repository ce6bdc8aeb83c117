//! The job store's contract, the same for both implementations: SQLite always, PostgreSQL
//! when `scripts/test-backends.sh` runs one (SPINRATE_TEST_DATABASE_URL). Claims race from
//! several threads: each job goes to one claimant, once; a lapsed lease is taken back once.

use std::collections::HashSet;
use std::sync::{Arc, Barrier};
use std::time::Duration;

use serde_json::json;
use spinrate::service::job::{JobStatus, timestamp_now};
use spinrate::service::store::{
    Abandoned, Finish, Inserted, JobStore, Lease, NewJob, PostgresStore, SqliteStore,
};
use uuid::Uuid;

const LEASE: Duration = Duration::from_secs(30);

/// Each store under test, with what keeps it alive (a temporary folder).
fn stores() -> Vec<(Arc<dyn JobStore>, Option<tempfile::TempDir>)> {
    let dir = tempfile::tempdir().unwrap();
    let sqlite = SqliteStore::open(&dir.path().join("spinrate.db")).unwrap();
    let mut stores: Vec<(Arc<dyn JobStore>, Option<tempfile::TempDir>)> =
        vec![(Arc::new(sqlite), Some(dir))];
    match std::env::var("SPINRATE_TEST_DATABASE_URL") {
        Ok(server_url) => stores.push((Arc::new(fresh_postgres(&server_url)), None)),
        Err(_) => eprintln!("job_store: PostgreSQL not tested (SPINRATE_TEST_DATABASE_URL unset)"),
    }
    stores
}

fn fresh_postgres(server_url: &str) -> PostgresStore {
    let name = format!("store_{}", Uuid::now_v7().simple());
    let mut admin = postgres::Client::connect(server_url, postgres::NoTls).unwrap();
    admin
        .batch_execute(&format!("CREATE DATABASE {name}"))
        .unwrap();
    let (server, _) = server_url.rsplit_once('/').unwrap();
    PostgresStore::open(&format!("{server}/{name}")).unwrap()
}

fn new_job() -> NewJob {
    NewJob {
        id: Uuid::now_v7(),
        owner: None,
        created_at: timestamp_now(),
        idempotency_key: None,
        request_fingerprint: "f".into(),
        upload_filename: Some("spin.mp4".into()),
        upload_bytes: 1,
        clip_file: "clip.mp4".into(),
        clip_info: json!({}),
        metadata: json!({}),
        warnings: json!([]),
    }
}

fn insert(store: &dyn JobStore, capacity: usize) -> Uuid {
    match store.insert(&new_job(), capacity).unwrap() {
        Inserted::Stored(job) => job.id,
        other => panic!("not stored: {other:?}"),
    }
}

#[test]
fn racing_claimants_each_get_distinct_jobs_and_every_job_is_claimed_once() {
    for (store, _keep) in stores() {
        let ids: HashSet<Uuid> = (0..40).map(|_| insert(store.as_ref(), 100)).collect();
        let claimants = 4;
        let start = Arc::new(Barrier::new(claimants));
        let threads: Vec<_> = (0..claimants)
            .map(|index| {
                let (store, start) = (Arc::clone(&store), Arc::clone(&start));
                std::thread::spawn(move || {
                    start.wait();
                    let mut claimed = Vec::new();
                    while let Some(job) = claim_with_retry(store.as_ref(), index) {
                        assert_eq!(job.attempts, 1);
                        claimed.push(job.id);
                    }
                    claimed
                })
            })
            .collect();
        let mut all = Vec::new();
        for thread in threads {
            all.extend(thread.join().unwrap());
        }
        let distinct: HashSet<Uuid> = all.iter().copied().collect();
        assert_eq!(
            all.len(),
            ids.len(),
            "{}: no job claimed twice",
            store.describe()
        );
        assert_eq!(distinct, ids, "{}", store.describe());
    }
}

/// SQLite answers a writer racing others with `database is busy` past its timeout: the
/// worker loop retries such claims, and so does this.
fn claim_with_retry(
    store: &dyn JobStore,
    index: usize,
) -> Option<spinrate::service::job::JobRecord> {
    loop {
        match store.claim_next(&format!("claimant-{index}"), &timestamp_now(), LEASE) {
            Ok(job) => return job,
            Err(error) if error.fault() == spinrate::service::store::StoreFault::Busy => {}
            Err(error) => panic!("claim failed: {error}"),
        }
    }
}

#[test]
fn a_lapsed_lease_is_taken_back_once_and_the_late_worker_stores_nothing() {
    for (store, _keep) in stores() {
        let id = insert(store.as_ref(), 100);
        let job = store
            .claim_next("dies", &timestamp_now(), Duration::from_secs(1))
            .unwrap()
            .unwrap();
        assert_eq!(job.id, id);
        std::thread::sleep(Duration::from_millis(1100));
        let now = timestamp_now();
        let first = store
            .requeue_abandoned(Abandoned::LeaseExpired, &now, 3)
            .unwrap();
        let second = store
            .requeue_abandoned(Abandoned::LeaseExpired, &now, 3)
            .unwrap();
        assert_eq!(
            (first.requeued, second.requeued),
            (1, 0),
            "{}",
            store.describe()
        );
        assert_eq!(store.renew_lease(id, 1, LEASE).unwrap(), Lease::Lost);
        let late = Finish::Failed(spinrate::service::job::JobError {
            code: "x".into(),
            message: "late".into(),
        });
        assert!(!store.finish(id, 1, &timestamp_now(), &late).unwrap());
        let rerun = store
            .claim_next("takes-over", &timestamp_now(), LEASE)
            .unwrap()
            .unwrap();
        assert_eq!(rerun.attempts, 2);
        let done = Finish::Succeeded {
            result: json!({"rpm": 1.0}),
            diagnostics: json!({}),
        };
        assert!(store.finish(id, 2, &timestamp_now(), &done).unwrap());
        assert_eq!(store.get(id).unwrap().unwrap().status, JobStatus::Succeeded);
    }
}

#[test]
fn a_cancel_request_reaches_the_lease_holder_and_a_full_queue_refuses_the_insert() {
    for (store, _keep) in stores() {
        let running = insert(store.as_ref(), 2);
        store
            .claim_next("w", &timestamp_now(), LEASE)
            .unwrap()
            .unwrap();
        store.cancel(running, &timestamp_now()).unwrap();
        assert_eq!(
            store.renew_lease(running, 1, LEASE).unwrap(),
            Lease::Held {
                cancel_requested: true
            },
            "{}",
            store.describe()
        );
        insert(store.as_ref(), 2);
        insert(store.as_ref(), 2);
        assert!(matches!(
            store.insert(&new_job(), 2).unwrap(),
            Inserted::QueueFull
        ));
        let stats = store.queue_stats().unwrap();
        assert_eq!(
            (stats.queued, stats.running),
            (2, 1),
            "{}",
            store.describe()
        );
        assert!(stats.oldest_queued_at.is_some());
    }
}
