//! Access control over real HTTP: keys made with the real `spinrate keys` command, a client
//! confined to its own jobs (404 for another's, so ids do not leak), admin rights, revocation,
//! per-key limits, and state-changing requests from another site's page refused.

mod service_support;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use reqwest::header::{AUTHORIZATION, HeaderMap, HeaderValue};
use service_support::*;
use spinrate::service::access::AuthMode;
use spinrate::service::backends::Backend;
use spinrate::service::{Components, Config};

/// `spinrate keys` on a server's key store: its data directory, or its shared database.
struct KeyCommand {
    data_dir: PathBuf,
    database_url: Option<String>,
}

impl KeyCommand {
    fn for_config(config: &Config) -> Self {
        Self::new(&config.data_dir, &config.backend)
    }

    fn for_server(server: &TestServer) -> Self {
        Self::new(server.data_dir.path(), &server.backend)
    }

    fn new(data_dir: &Path, backend: &Backend) -> Self {
        let database_url = match backend {
            Backend::Local => None,
            Backend::Shared { database_url, .. } => Some(database_url.clone()),
        };
        Self {
            data_dir: data_dir.to_owned(),
            database_url,
        }
    }

    /// Runs `spinrate keys ARGS`; its stdout.
    fn run(&self, args: &[&str]) -> String {
        let mut command = Command::new(env!("CARGO_BIN_EXE_spinrate"));
        command
            .arg("keys")
            .args(args)
            .arg("--data-dir")
            .arg(&self.data_dir);
        if let Some(url) = &self.database_url {
            command.args(["--database-url", url]);
        }
        let output = command.output().expect("run spinrate keys");
        assert!(
            output.status.success(),
            "spinrate keys {args:?}: {}",
            String::from_utf8_lossy(&output.stderr)
        );
        String::from_utf8(output.stdout).unwrap()
    }

    /// A new key's token.
    fn create(&self, name: &str, extra: &[&str]) -> String {
        let mut args = vec!["create", "--name", name];
        args.extend_from_slice(extra);
        self.run(&args).trim().to_owned()
    }
}

fn client_with(token: &str) -> reqwest::Client {
    let mut headers = HeaderMap::new();
    headers.insert(
        AUTHORIZATION,
        HeaderValue::from_str(&format!("Bearer {token}")).unwrap(),
    );
    reqwest::Client::builder()
        .default_headers(headers)
        .timeout(Duration::from_secs(60))
        .build()
        .unwrap()
}

/// A keyed server whose data directory already holds the keys `make_keys` creates.
async fn keyed_server(
    configure: impl FnOnce(&mut Config),
    make_keys: impl FnOnce(&KeyCommand) -> Vec<String>,
) -> (TestServer, Vec<String>) {
    let mut tokens = Vec::new();
    let server = TestServer::start(
        |config| {
            config.auth = AuthMode::Keys;
            configure(config);
            tokens = make_keys(&KeyCommand::for_config(config));
        },
        Components::standard(),
    )
    .await;
    (server, tokens)
}

/// An upload as another site's page would make it from a visitor's browser.
async fn upload_from_another_site(
    client: &reqwest::Client,
    server: &TestServer,
    clip: &Path,
) -> reqwest::Response {
    let bytes = std::fs::read(clip).unwrap();
    let form = reqwest::multipart::Form::new().part(
        "video",
        reqwest::multipart::Part::bytes(bytes).file_name("a.mp4"),
    );
    client
        .post(server.url("/v1/jobs"))
        .header("Origin", "https://evil.example")
        .multipart(form)
        .send()
        .await
        .unwrap()
}

async fn status_of(response: reqwest::Response) -> (u16, String) {
    let status = response.status().as_u16();
    let body: serde_json::Value = response.json().await.unwrap_or_default();
    (
        status,
        body["error"]["code"].as_str().unwrap_or("").to_owned(),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn each_key_sees_only_its_own_jobs_an_admin_sees_all_and_a_revoked_key_is_refused() {
    let (server, tokens) = keyed_server(
        |_| {},
        |keys| {
            vec![
                keys.create("alice", &[]),
                keys.create("bob", &[]),
                keys.create("ops", &["--admin"]),
            ]
        },
    )
    .await;
    let base = server.base.as_str();
    let (alice, bob, admin) = (
        client_with(&tokens[0]),
        client_with(&tokens[1]),
        client_with(&tokens[2]),
    );
    let clips = tempfile::tempdir().unwrap();
    let first = clip(clips.path(), "a.mp4", 60.0, 30);
    let second = clip(clips.path(), "b.mp4", 90.0, 30);

    let bytes = std::fs::read(&first).unwrap();
    let response = upload_bytes(&alice, base, bytes, "a.mp4", None, Some("k1")).await;
    assert_eq!(response.status(), 202);
    let alices: serde_json::Value = response.json().await.unwrap();
    let id = alices["id"].as_str().unwrap();
    let finished = wait_finished(&alice, base, id, Duration::from_secs(120)).await;
    assert_eq!(finished["status"], "succeeded", "{finished}");

    // Bob cannot see, list, cancel or read anything of it: to him it does not exist.
    for path in [
        format!("/v1/jobs/{id}"),
        format!("/v1/jobs/{id}/diagnostics"),
        format!("/v1/jobs/{id}/overlay.png"),
    ] {
        let (status, code) = status_of(bob.get(server.url(&path)).send().await.unwrap()).await;
        assert_eq!((status, code.as_str()), (404, "job_not_found"), "{path}");
    }
    let cancel = bob.post(server.url(&format!("/v1/jobs/{id}/cancel")));
    let (status, code) = status_of(cancel.send().await.unwrap()).await;
    assert_eq!((status, code.as_str()), (404, "job_not_found"));
    assert_eq!(
        list_jobs(&bob, base, "").await["jobs"],
        serde_json::json!([])
    );
    // The same Idempotency-Key from Bob is his own: a new job, not Alice's replayed.
    let bytes = std::fs::read(&second).unwrap();
    let response = upload_bytes(&bob, base, bytes, "b.mp4", None, Some("k1")).await;
    assert_eq!(response.status(), 202);
    assert!(response.headers().get("idempotent-replayed").is_none());
    let bobs: serde_json::Value = response.json().await.unwrap();
    assert_ne!(bobs["id"], alices["id"]);
    // Alice's replay still finds hers.
    let bytes = std::fs::read(&first).unwrap();
    let replay = upload_bytes(&alice, base, bytes, "a.mp4", None, Some("k1")).await;
    assert_eq!(replay.headers()["idempotent-replayed"], "true");

    // The admin key sees both and reaches /metrics; a plain key does not.
    let listed = list_jobs(&admin, base, "").await;
    assert_eq!(listed["jobs"].as_array().unwrap().len(), 2, "{listed}");
    assert_eq!(
        admin
            .get(server.url("/metrics"))
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
    let (status, code) = status_of(alice.get(server.url("/metrics")).send().await.unwrap()).await;
    assert_eq!((status, code.as_str()), (403, "admin_required"));

    // No key, a wrong key: 401 with a challenge. The open routes stay open.
    let anonymous = client();
    let response = anonymous.get(server.url("/v1/jobs")).send().await.unwrap();
    assert_eq!(response.headers()["www-authenticate"], "Bearer");
    assert_eq!(status_of(response).await, (401, "missing_api_key".into()));
    let wrong = client_with("spk_0000");
    let response = wrong.get(server.url("/v1/jobs")).send().await.unwrap();
    assert_eq!(status_of(response).await, (401, "invalid_api_key".into()));
    // Another site's page posting without a key (a visitor's browser) is refused outright.
    let forged = upload_from_another_site(&anonymous, &server, &first).await;
    assert_eq!(
        status_of(forged).await,
        (403, "cross_origin_refused".into())
    );
    for path in ["/healthz", "/readyz", "/", "/openapi.yaml", "/capture"] {
        let response = anonymous.get(server.url(path)).send().await.unwrap();
        assert_eq!(response.status(), 200, "{path}");
    }

    // Revoked while the server runs: refused from the next request on.
    let revoked = KeyCommand::for_server(&server).run(&["revoke", "bob"]);
    assert!(revoked.starts_with("revoked bob"), "{revoked}");
    let response = bob.get(server.url("/v1/jobs")).send().await.unwrap();
    assert_eq!(status_of(response).await, (401, "invalid_api_key".into()));
    let listing = KeyCommand::for_server(&server).run(&["list"]);
    assert_eq!(listing.lines().count(), 1 + 3, "{listing}");
    assert!(!listing.contains(&tokens[0]), "tokens are never listed");
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_key_past_its_upload_rate_or_jobs_in_flight_gets_429_with_retry_after() {
    let (server, tokens) = keyed_server(
        |config| config.workers = 0,
        |keys| {
            vec![
                keys.create("bursty", &["--uploads-per-minute", "2"]),
                keys.create("busy", &["--max-jobs-in-flight", "1"]),
            ]
        },
    )
    .await;
    let base = server.base.as_str();
    let clips = tempfile::tempdir().unwrap();
    let clip = clip(clips.path(), "a.mp4", 60.0, 30);

    let bursty = client_with(&tokens[0]);
    submit(&bursty, base, &clip).await;
    submit(&bursty, base, &clip).await;
    let refused = upload(&bursty, base, &clip, None).await;
    let wait: u64 = refused.headers()["retry-after"]
        .to_str()
        .unwrap()
        .parse()
        .unwrap();
    assert!((50..=60).contains(&wait), "Retry-After {wait}");
    assert_eq!(
        status_of(refused).await,
        (429, "upload_rate_exceeded".into())
    );

    // With no workers its one job stays queued, so a second is one too many.
    let busy = client_with(&tokens[1]);
    submit(&busy, base, &clip).await;
    let refused = upload(&busy, base, &clip, None).await;
    assert!(refused.headers().contains_key("retry-after"));
    assert_eq!(
        status_of(refused).await,
        (429, "too_many_jobs_in_flight".into())
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn state_changing_requests_from_another_sites_page_are_refused() {
    // Open (loopback, no keys): the Origin check is what stops another page.
    let server = TestServer::start(|c| c.workers = 0, Components::standard()).await;
    let base = server.base.as_str();
    let clips = tempfile::tempdir().unwrap();
    let clip = clip(clips.path(), "a.mp4", 60.0, 30);
    let id = submit(&server.client, base, &clip).await;

    let foreign = upload_from_another_site(&server.client, &server, &clip).await;
    // Its body was never read, so the connection is not offered for the next request.
    assert_eq!(foreign.headers()["connection"], "close");
    assert_eq!(
        status_of(foreign).await,
        (403, "cross_origin_refused".into())
    );
    let cancel = server
        .client
        .post(server.url(&format!("/v1/jobs/{id}/cancel")))
        .header("Origin", "https://evil.example")
        .send()
        .await
        .unwrap();
    assert_eq!(
        status_of(cancel).await,
        (403, "cross_origin_refused".into())
    );
    assert_eq!(get_job(&server.client, base, &id).await["status"], "queued");
    assert_eq!(
        list_jobs(&server.client, base, "").await["jobs"]
            .as_array()
            .unwrap()
            .len(),
        1
    );
    // The dashboard's own page sends its own origin, and is let through.
    let own_origin = server.base.clone();
    let cancel = server
        .client
        .post(server.url(&format!("/v1/jobs/{id}/cancel")))
        .header("Origin", own_origin)
        .send()
        .await
        .unwrap();
    assert_eq!(cancel.status(), 200);
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_keyed_server_without_any_key_refuses_to_start_and_says_how_to_make_one() {
    let data_dir = tempfile::tempdir().unwrap();
    let mut config = Config::new(data_dir.path(), "127.0.0.1:0");
    config.backend = shared_backend().unwrap_or(Backend::Local);
    config.auth = AuthMode::Keys;
    let error = match spinrate::service::start(config, Components::standard()).await {
        Ok(_) => panic!("started without a key"),
        Err(error) => error.to_string(),
    };
    assert!(error.contains("spinrate keys create"), "{error}");
}
