//! The router in memory (tower's `oneshot`, no socket) and `openapi.yaml` against the code's
//! one list of routes.

mod service_support;

use std::collections::BTreeSet;

use axum::body::Body;
use axum::http::{Method, Request, StatusCode};
use serde_json::Value;
use service_support::TestServer;
use spinrate::service::{Components, api};
use tower::ServiceExt;

fn openapi_routes() -> (BTreeSet<(String, String)>, serde_norway::Value) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/openapi.yaml");
    let text = std::fs::read_to_string(path).expect("openapi.yaml at the top level");
    let doc: serde_norway::Value = serde_norway::from_str(&text).expect("openapi.yaml parses");
    let paths = doc["paths"].as_mapping().expect("a paths map");
    let mut routes = BTreeSet::new();
    for (path, item) in paths {
        let path = path.as_str().unwrap().to_owned();
        for (method, _) in item.as_mapping().unwrap() {
            let method = method.as_str().unwrap();
            if ["get", "post", "put", "delete", "patch", "head", "options"].contains(&method) {
                routes.insert((method.to_ascii_uppercase(), path.clone()));
            }
        }
    }
    (routes, doc)
}

#[test]
fn openapi_lists_exactly_the_routes_the_router_serves() {
    let (documented, _) = openapi_routes();
    let served: BTreeSet<(String, String)> = api::route_list()
        .into_iter()
        .map(|(method, path)| (method.as_str().to_owned(), path.to_owned()))
        .collect();
    let undocumented: Vec<_> = served.difference(&documented).collect();
    let unserved: Vec<_> = documented.difference(&served).collect();
    assert!(
        undocumented.is_empty(),
        "routes missing from openapi.yaml: {undocumented:?}"
    );
    assert!(
        unserved.is_empty(),
        "openapi.yaml routes the router lacks: {unserved:?}"
    );
}

#[test]
fn every_schema_reference_in_openapi_resolves() {
    let (_, doc) = openapi_routes();
    let text = serde_norway::to_string(&doc).unwrap();
    for reference in text.split("$ref: ").skip(1) {
        let target = reference
            .split_whitespace()
            .next()
            .unwrap()
            .trim_matches(|c| c == '\'' || c == '"');
        let (kind, name) = target
            .strip_prefix("#/components/")
            .and_then(|rest| rest.split_once('/'))
            .unwrap_or_else(|| panic!("unexpected reference {target}"));
        let table = doc["components"][kind]
            .as_mapping()
            .unwrap_or_else(|| panic!("no components.{kind} for {target}"));
        assert!(table.contains_key(name), "dangling reference {target}");
    }
}

#[test]
fn every_keyed_operation_documents_the_refusals_of_the_access_layer() {
    let (_, doc) = openapi_routes();
    assert_eq!(
        doc["security"][0]["apiKey"],
        serde_norway::Value::Sequence(vec![])
    );
    for (path, item) in doc["paths"].as_mapping().unwrap() {
        let path = path.as_str().unwrap();
        for (method, operation) in item.as_mapping().unwrap() {
            let open = operation
                .get("security")
                .and_then(|s| s.as_sequence())
                .is_some_and(|s| s.is_empty());
            let keyed = path.starts_with("/v1") || path == "/metrics";
            assert_eq!(
                open, !keyed,
                "{method:?} {path}: open only outside /v1 and /metrics"
            );
            if keyed {
                let responses = &operation["responses"];
                for status in ["401", "403"] {
                    assert!(
                        responses.get(status).is_some(),
                        "{method:?} {path} does not document {status}"
                    );
                }
            }
        }
    }
}

async fn call(app: &axum::Router, method: Method, uri: &str) -> (StatusCode, Value) {
    let response = app
        .clone()
        .oneshot(
            Request::builder()
                .method(method)
                .uri(uri)
                .body(Body::empty())
                .unwrap(),
        )
        .await
        .unwrap();
    let status = response.status();
    let bytes = axum::body::to_bytes(response.into_body(), 1 << 20)
        .await
        .unwrap();
    let body = serde_json::from_slice(&bytes).unwrap_or(Value::Null);
    (status, body)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_listed_route_is_served_and_strays_get_json_errors() {
    let server = TestServer::start(|c| c.workers = 0, Components::standard()).await;
    let app = spinrate::service::app(server.service.as_ref().unwrap().state().clone());
    let some_id = "0190a1b2-c3d4-7e5f-8a9b-0c1d2e3f4a5b";
    for (method, path) in api::route_list() {
        let uri = path.replace("{id}", some_id);
        let (status, body) = call(&app, method.clone(), &uri).await;
        assert_ne!(status, StatusCode::METHOD_NOT_ALLOWED, "{method} {path}");
        if status == StatusCode::NOT_FOUND {
            // Only job lookups may 404, and then with the job code, not the router's.
            assert_eq!(body["error"]["code"], "job_not_found", "{method} {path}");
        }
    }

    let (status, body) = call(&app, Method::GET, "/v2/nothing").await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    assert_eq!(body["error"]["code"], "route_not_found");
    let (status, body) = call(&app, Method::DELETE, "/v1/jobs").await;
    assert_eq!(status, StatusCode::METHOD_NOT_ALLOWED);
    assert_eq!(body["error"]["code"], "method_not_allowed");

    let (status, body) = call(&app, Method::GET, "/healthz").await;
    assert_eq!(
        (status, body["status"].as_str()),
        (StatusCode::OK, Some("ok"))
    );
    let (status, body) = call(&app, Method::GET, "/readyz").await;
    assert_eq!(status, StatusCode::OK, "{body}");
    assert_eq!(body["checks"]["database"], "ok");

    let response = app
        .clone()
        .oneshot(
            Request::builder()
                .uri("/metrics")
                .body(Body::empty())
                .unwrap(),
        )
        .await
        .unwrap();
    assert!(
        response.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/plain; version=0.0.4")
    );
    let text = String::from_utf8(
        axum::body::to_bytes(response.into_body(), 1 << 20)
            .await
            .unwrap()
            .to_vec(),
    )
    .unwrap();
    assert!(text.contains("spinrate_queue_depth 0"));
    assert!(text.contains(
        "spinrate_http_requests_total{route=\"unmatched\",method=\"GET\",status=\"404\"} 1"
    ));
    server.shutdown().await;
}
