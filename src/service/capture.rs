//! The phone capture page at `GET /capture`: film with the rear camera (set up as
//! `/v1/capture-profile` advises, where the browser allows), upload, read the answer. Installs
//! to the home screen (web app manifest, icons drawn here, so no image file is stored). Like
//! the dashboard it is compiled in and is a client of the public API only.

use std::f64::consts::TAU;
use std::io::Cursor;
use std::sync::OnceLock;

use axum::http::{HeaderMap, Method};
use axum::response::Response;
use axum::routing::get;
use image::{ImageFormat, Rgba, RgbaImage};

use super::dashboard::{Asset, content_etag, serve, serve_static};
use super::http::Endpoint;

static PAGE: Asset = Asset::new(
    include_str!("capture/index.html"),
    "text/html; charset=utf-8",
);
static SCRIPT: Asset = Asset::new(
    include_str!("capture/capture.js"),
    "text/javascript; charset=utf-8",
);
static STYLE: Asset = Asset::new(
    include_str!("capture/capture.css"),
    "text/css; charset=utf-8",
);
static MANIFEST: Asset = Asset::new(
    include_str!("capture/manifest.webmanifest"),
    "application/manifest+json",
);

/// The capture page's routes, for [`super::api::endpoints`].
pub fn endpoints<S: Clone + Send + Sync + 'static>() -> Vec<Endpoint<S>> {
    let asset = |path, asset: &'static Asset| {
        Endpoint::new(
            Method::GET,
            path,
            get(move |headers: HeaderMap| async move { serve(asset, &headers) }),
        )
    };
    vec![
        asset("/capture", &PAGE),
        asset("/capture/capture.js", &SCRIPT),
        asset("/capture/capture.css", &STYLE),
        asset("/capture/manifest.webmanifest", &MANIFEST),
        Endpoint::new(
            Method::GET,
            "/capture/icon-192.png",
            get(|headers: HeaderMap| async move { icon(192, &headers) }),
        ),
        Endpoint::new(
            Method::GET,
            "/capture/icon-512.png",
            get(|headers: HeaderMap| async move { icon(512, &headers) }),
        ),
    ]
}

/// The app icon at `size`² pixels, drawn once per size: a disc with three blades.
fn icon(size: u32, request: &HeaderMap) -> Response {
    static SMALL: OnceLock<(Vec<u8>, String)> = OnceLock::new();
    static LARGE: OnceLock<(Vec<u8>, String)> = OnceLock::new();
    let cell = if size <= 192 { &SMALL } else { &LARGE };
    let (png, etag) = cell.get_or_init(|| {
        let png = draw_icon(size);
        let etag = content_etag(&png);
        (png, etag)
    });
    serve_static(png, "image/png", etag, request)
}

fn draw_icon(size: u32) -> Vec<u8> {
    let background = Rgba([31, 78, 121, 255]);
    let disc = Rgba([246, 248, 250, 255]);
    let blade = Rgba([207, 34, 46, 255]);
    let centre = f64::from(size) / 2.0;
    let radius = centre * 0.78;
    let image = RgbaImage::from_fn(size, size, |x, y| {
        let (dx, dy) = (f64::from(x) + 0.5 - centre, f64::from(y) + 0.5 - centre);
        let r = dx.hypot(dy);
        if r > radius {
            return background;
        }
        // Three blades: the angle within each third of a turn, narrowing outwards.
        let turn = (dy.atan2(dx) / TAU).rem_euclid(1.0 / 3.0) * 3.0;
        let half_width = 0.12 * (1.0 - 0.5 * r / radius);
        if r > radius * 0.12 && (turn - 0.5).abs() < half_width {
            blade
        } else {
            disc
        }
    });
    let mut png = Vec::new();
    image
        .write_to(&mut Cursor::new(&mut png), ImageFormat::Png)
        .expect("a PNG is written to memory");
    png
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_page_loads_only_its_own_assets_and_the_manifest_names_its_icons() {
        for asset in [&PAGE, &SCRIPT, &STYLE] {
            assert!(!asset.body().contains("http://") && !asset.body().contains("https://"));
        }
        let routes = endpoints::<()>();
        assert!(PAGE.body().contains("/dashboard/api-key.js"));
        for route in routes.iter().map(|e| e.path).filter(|p| *p != "/capture") {
            assert!(
                PAGE.body().contains(route) || MANIFEST.body().contains(route),
                "nothing loads {route}"
            );
        }
        let manifest: serde_json::Value = serde_json::from_str(MANIFEST.body()).unwrap();
        assert_eq!(manifest["start_url"], "/capture");
        assert!(!PAGE.body().contains("<script>"), "no inline script (CSP)");
    }

    #[test]
    fn icons_are_pngs_of_the_announced_size() {
        for size in [192, 512] {
            let decoded = image::load_from_memory(&draw_icon(size)).unwrap();
            assert_eq!((decoded.width(), decoded.height()), (size, size));
        }
    }
}
