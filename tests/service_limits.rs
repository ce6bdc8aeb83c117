//! Slow and greedy clients against the real server over raw TCP: dripped headers, idle
//! connections and stalled bodies are cut off within the configured times (their partial
//! uploads deleted) while a normal client is served, and uploads beyond the upload slots or
//! the queue are refused before their body is read.

mod service_support;

use std::time::{Duration, Instant};

use service_support::*;
use spinrate::service::Components;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

const BOUNDARY: &str = "spinrate-test-boundary";

/// The head and body of a multipart upload of `video`, as a client would send them.
fn upload_request(video: &[u8], extra_headers: &str) -> (String, Vec<u8>) {
    let mut body = format!(
        "--{BOUNDARY}\r\nContent-Disposition: form-data; name=\"video\"; filename=\"a.mp4\"\r\n\
         Content-Type: video/mp4\r\n\r\n"
    )
    .into_bytes();
    body.extend_from_slice(video);
    body.extend_from_slice(format!("\r\n--{BOUNDARY}--\r\n").as_bytes());
    let head = format!(
        "POST /v1/jobs HTTP/1.1\r\nHost: test\r\nContent-Type: multipart/form-data; \
         boundary={BOUNDARY}\r\nContent-Length: {}\r\n{extra_headers}\r\n",
        body.len()
    );
    (head, body)
}

/// A one-second clip (kept in the returned folder) and its bytes.
fn small_clip() -> (tempfile::TempDir, std::path::PathBuf, Vec<u8>) {
    let clips = tempfile::tempdir().unwrap();
    let clip = clip(clips.path(), "a.mp4", 60.0, 30);
    let video = std::fs::read(&clip).unwrap();
    (clips, clip, video)
}

fn address(server: &TestServer) -> String {
    server.base.trim_start_matches("http://").to_owned()
}

/// Reads until the server closes the connection; what it sent, and when it closed.
async fn read_until_closed(stream: &mut TcpStream, limit: Duration) -> (String, Duration) {
    let started = Instant::now();
    let mut received = Vec::new();
    let mut buffer = [0u8; 4096];
    loop {
        let read = tokio::time::timeout(limit, stream.read(&mut buffer))
            .await
            .unwrap_or_else(|_| panic!("still open after {limit:?}"));
        match read {
            Ok(0) | Err(_) => break,
            Ok(n) => received.extend_from_slice(&buffer[..n]),
        }
    }
    (
        String::from_utf8_lossy(&received).into_owned(),
        started.elapsed(),
    )
}

fn partial_uploads(server: &TestServer) -> usize {
    std::fs::read_dir(server.data_dir.path().join("tmp"))
        .unwrap()
        .count()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_headers_idle_connections_and_stalled_bodies_are_cut_off_while_others_are_served() {
    let server = TestServer::start(
        |c| {
            c.workers = 0;
            c.http.header_timeout = Duration::from_secs(1);
            c.http.body_idle_timeout = Duration::from_secs(1);
        },
        Components::standard(),
    )
    .await;
    let addr = address(&server);
    let (_clips, clip, video) = small_clip();

    // Connected, says nothing.
    let mut idle = TcpStream::connect(&addr).await.unwrap();
    // Headers at a byte every 200 ms: alive, but never done within the header time.
    let mut dripping = TcpStream::connect(&addr).await.unwrap();
    let drip = tokio::spawn(async move {
        for byte in b"GET /healthz HTTP/1.1\r\nHost: test\r\nX-Slow: "
            .iter()
            .cycle()
        {
            if dripping.write_all(&[*byte]).await.is_err() {
                break;
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
        dripping
    });
    // A body that stops half-way.
    let mut stalled = TcpStream::connect(&addr).await.unwrap();
    let (head, body) = upload_request(&video, "");
    stalled.write_all(head.as_bytes()).await.unwrap();
    stalled.write_all(&body[..body.len() / 2]).await.unwrap();

    // Meanwhile an ordinary client is served.
    let normal = submit(&server.client, &server.base, &clip).await;
    assert!(!normal.is_empty());

    let (said, after) = read_until_closed(&mut idle, Duration::from_secs(5)).await;
    assert!(
        after < Duration::from_secs(4),
        "idle closed after {after:?}"
    );
    assert!(!said.contains("200 OK"), "{said}");
    let mut dripping = tokio::time::timeout(Duration::from_secs(5), drip)
        .await
        .expect("the dripping client is cut off")
        .unwrap();
    let (said, _) = read_until_closed(&mut dripping, Duration::from_secs(1)).await;
    assert!(!said.contains("200 OK"), "{said}");
    let (said, after) = read_until_closed(&mut stalled, Duration::from_secs(5)).await;
    assert!(
        after < Duration::from_secs(4),
        "stalled closed after {after:?}"
    );
    assert!(said.starts_with("HTTP/1.1 408"), "{said}");
    assert!(said.contains("body_timeout"), "{said}");
    assert_eq!(partial_uploads(&server), 0, "the partial upload is deleted");
    let metrics = metrics(&server.client, &server.base).await;
    assert!(
        metrics.contains("spinrate_uploads_rejected_total{code=\"body_timeout\"} 1"),
        "{metrics}"
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn uploads_beyond_the_slots_or_the_queue_are_refused_before_their_body_is_read() {
    let server = TestServer::start(
        |c| {
            c.workers = 0;
            c.queue_capacity = 2;
            c.http.max_concurrent_uploads = 2;
            c.http.body_idle_timeout = Duration::from_secs(30);
        },
        Components::standard(),
    )
    .await;
    let addr = address(&server);
    let (_clips, clip, video) = small_clip();
    let (head, body) = upload_request(&video, "");

    // Two uploads in progress hold both slots.
    let mut holders = Vec::new();
    for _ in 0..2 {
        let mut stream = TcpStream::connect(&addr).await.unwrap();
        stream.write_all(head.as_bytes()).await.unwrap();
        stream.write_all(&body[..body.len() / 2]).await.unwrap();
        holders.push(stream);
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(partial_uploads(&server), 2);

    // A third that waits for permission to send its body is told no, and sends nothing.
    let (head, body) = upload_request(&video, "Expect: 100-continue\r\n");
    let mut third = TcpStream::connect(&addr).await.unwrap();
    third.write_all(head.as_bytes()).await.unwrap();
    let (said, after) = read_until_closed(&mut third, Duration::from_secs(5)).await;
    assert!(after < Duration::from_secs(2), "answered after {after:?}");
    assert!(said.starts_with("HTTP/1.1 503"), "{said}");
    assert!(!said.contains("100 Continue"), "{said}");
    assert!(said.contains("too_many_uploads"), "{said}");
    assert!(said.to_ascii_lowercase().contains("retry-after:"), "{said}");
    assert_eq!(partial_uploads(&server), 2, "nothing of it was stored");

    // One holder finishes: its job takes one of the two queue slots. The other holder still
    // has the second, so an upload now is refused for the queue, again before its body.
    let mut finishing = holders.pop().unwrap();
    finishing.write_all(&body[body.len() / 2..]).await.unwrap();
    let (said, _) = read_until_closed_or_answered(&mut finishing).await;
    assert!(said.starts_with("HTTP/1.1 202"), "{said}");
    let mut fourth = TcpStream::connect(&addr).await.unwrap();
    fourth.write_all(head.as_bytes()).await.unwrap();
    let (said, _) = read_until_closed(&mut fourth, Duration::from_secs(5)).await;
    assert!(said.starts_with("HTTP/1.1 503"), "{said}");
    assert!(said.contains("queue_full"), "{said}");

    // The other holder hangs up: its slot and its partial file go.
    drop(holders);
    let started = Instant::now();
    while partial_uploads(&server) > 0 {
        assert!(
            started.elapsed() < Duration::from_secs(5),
            "a dropped upload's partial file stays"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    submit(&server.client, &server.base, &clip).await;
    server.shutdown().await;
}

/// Reads one response (the server keeps a good connection open, so stop at the JSON's end).
async fn read_until_closed_or_answered(stream: &mut TcpStream) -> (String, Duration) {
    let started = Instant::now();
    let mut received = Vec::new();
    let mut buffer = [0u8; 4096];
    while !String::from_utf8_lossy(&received).trim_end().ends_with('}') {
        let read = tokio::time::timeout(Duration::from_secs(30), stream.read(&mut buffer))
            .await
            .expect("an answer");
        match read {
            Ok(0) | Err(_) => break,
            Ok(n) => received.extend_from_slice(&buffer[..n]),
        }
    }
    (
        String::from_utf8_lossy(&received).into_owned(),
        started.elapsed(),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn connections_past_the_cap_wait_their_turn_instead_of_failing() {
    let server = TestServer::start(
        |c| {
            c.workers = 0;
            c.http.max_connections = 2;
            c.http.header_timeout = Duration::from_secs(1);
        },
        Components::standard(),
    )
    .await;
    let addr = address(&server);
    let _idle: Vec<TcpStream> = vec![
        TcpStream::connect(&addr).await.unwrap(),
        TcpStream::connect(&addr).await.unwrap(),
    ];
    tokio::time::sleep(Duration::from_millis(100)).await;
    let started = Instant::now();
    let ready = server.get("/healthz").await;
    assert_eq!(ready.status(), 200);
    // It was served once the idle connections' header time ran out, not before.
    assert!(
        started.elapsed() >= Duration::from_millis(500),
        "{:?}",
        started.elapsed()
    );
    let metrics = metrics(&server.client, &server.base).await;
    assert!(
        metrics.contains("spinrate_http_connections_limit 2\n"),
        "{metrics}"
    );
    server.shutdown().await;
}
