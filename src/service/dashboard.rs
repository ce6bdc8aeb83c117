//! The dashboard at `GET /`: one page with its script and style sheet compiled into the
//! binary (no CDN, no build step, works offline). It is a client of the public API only.

use std::hash::{DefaultHasher, Hash, Hasher};
use std::sync::OnceLock;

use axum::http::{HeaderMap, HeaderValue, Method, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;

use super::http::{Endpoint, if_none_match, set_etag};

/// A file compiled into the binary, served with its ETag (also the capture page's, see
/// [`super::capture`]).
pub(super) struct Asset {
    body: &'static str,
    content_type: &'static str,
    etag: OnceLock<String>,
}

impl Asset {
    pub(super) const fn new(body: &'static str, content_type: &'static str) -> Self {
        Self {
            body,
            content_type,
            etag: OnceLock::new(),
        }
    }

    #[cfg(test)]
    pub(super) fn body(&self) -> &'static str {
        self.body
    }

    fn etag(&self) -> &str {
        self.etag.get_or_init(|| content_etag(self.body.as_bytes()))
    }
}

/// The ETag of a file compiled in (or drawn once): a hash of its bytes.
pub(super) fn content_etag(bytes: &[u8]) -> String {
    let mut hasher = DefaultHasher::new();
    bytes.hash(&mut hasher);
    format!("\"{:016x}\"", hasher.finish())
}

static PAGE: Asset = Asset::new(
    include_str!("dashboard/index.html"),
    "text/html; charset=utf-8",
);
static SCRIPT: Asset = Asset::new(
    include_str!("dashboard/app.js"),
    "text/javascript; charset=utf-8",
);
static STYLE: Asset = Asset::new(include_str!("dashboard/app.css"), "text/css; charset=utf-8");
/// The browser's API key, for this page and the capture page.
static API_KEY_SCRIPT: Asset = Asset::new(
    include_str!("dashboard/api-key.js"),
    "text/javascript; charset=utf-8",
);
/// The API's description, for clients and people (a 404 points here).
static OPENAPI: Asset = Asset::new(
    include_str!("../../openapi.yaml"),
    "application/yaml; charset=utf-8",
);

/// Only this origin's script, style, pictures (fetched with the API key and shown from `blob:`
/// URLs), API and manifest, and the camera's own stream; nothing inline, no framing.
const CONTENT_SECURITY_POLICY: &str = "default-src 'none'; script-src 'self'; style-src 'self'; \
     img-src 'self' data: blob:; media-src 'self' blob: mediastream:; connect-src 'self'; \
     manifest-src 'self'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'";

/// The dashboard's routes, for [`super::api::endpoints`].
pub fn endpoints<S: Clone + Send + Sync + 'static>() -> Vec<Endpoint<S>> {
    vec![
        Endpoint {
            method: Method::GET,
            path: "/",
            handler: get(|headers: HeaderMap| async move { serve(&PAGE, &headers) }),
        },
        Endpoint {
            method: Method::GET,
            path: "/dashboard/app.js",
            handler: get(|headers: HeaderMap| async move { serve(&SCRIPT, &headers) }),
        },
        Endpoint {
            method: Method::GET,
            path: "/dashboard/app.css",
            handler: get(|headers: HeaderMap| async move { serve(&STYLE, &headers) }),
        },
        Endpoint {
            method: Method::GET,
            path: "/dashboard/api-key.js",
            handler: get(|headers: HeaderMap| async move { serve(&API_KEY_SCRIPT, &headers) }),
        },
    ]
}

/// `GET /openapi.yaml`, served like the page's assets.
pub fn api_description<S: Clone + Send + Sync + 'static>() -> Endpoint<S> {
    Endpoint {
        method: Method::GET,
        path: "/openapi.yaml",
        handler: get(|headers: HeaderMap| async move { serve(&OPENAPI, &headers) }),
    }
}

pub(super) fn serve(asset: &'static Asset, request: &HeaderMap) -> Response {
    serve_static(
        asset.body.as_bytes(),
        asset.content_type,
        asset.etag(),
        request,
    )
}

/// A file that never changes while the binary runs: 304 to its ETag, revalidated on every
/// load, with the pages' security headers.
pub(super) fn serve_static(
    body: &'static [u8],
    content_type: &'static str,
    etag: &str,
    request: &HeaderMap,
) -> Response {
    let mut response = if if_none_match(request, etag) {
        StatusCode::NOT_MODIFIED.into_response()
    } else {
        (
            [(header::CONTENT_TYPE, HeaderValue::from_static(content_type))],
            body,
        )
            .into_response()
    };
    let headers = response.headers_mut();
    set_etag(headers, etag);
    // Revalidated on every load (a cheap 304), so a new binary's page is seen at once.
    headers.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    headers.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(CONTENT_SECURITY_POLICY),
    );
    // The capture page films; nothing here records sound.
    headers.insert(
        "permissions-policy",
        HeaderValue::from_static("camera=(self), microphone=()"),
    );
    response
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_page_links_only_embedded_assets_and_no_other_origin() {
        for asset in [&PAGE, &SCRIPT, &STYLE, &API_KEY_SCRIPT] {
            assert!(!asset.body.contains("http://") && !asset.body.contains("https://"));
        }
        let routes = endpoints::<()>();
        for route in routes.iter().map(|e| e.path).filter(|p| *p != "/") {
            assert!(PAGE.body.contains(route), "the page loads {route}");
        }
        assert!(!PAGE.body.contains("<script>"), "no inline script (CSP)");
        assert!(!PAGE.body.contains("style=\""), "no inline style (CSP)");
    }

    #[test]
    fn assets_answer_304_to_their_etag() {
        let mut request = HeaderMap::new();
        request.insert(
            header::IF_NONE_MATCH,
            HeaderValue::from_str(SCRIPT.etag()).unwrap(),
        );
        assert_eq!(serve(&SCRIPT, &request).status(), StatusCode::NOT_MODIFIED);
        let fresh = serve(&PAGE, &HeaderMap::new());
        assert_eq!(fresh.status(), StatusCode::OK);
        assert_eq!(
            fresh.headers()[header::CONTENT_TYPE],
            "text/html; charset=utf-8"
        );
        assert_ne!(PAGE.etag(), SCRIPT.etag());
    }
}
