//! Rectification: the affine map that turns the object's common ellipse into a circle, so
//! that equal rotation angles of the object become equal angles in the picture.
//!
//! Under an affine camera a circle in the object's plane images to an ellipse; stretching the
//! minor axis by a/b undoes the foreshortening. The map keeps the major axis's direction and
//! length, so plane coordinates stay in pixels.

use super::types::EllipseParams;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rectification {
    pub cx: f64,
    pub cy: f64,
    /// Orientation of the ellipse's major axis (radians).
    pub theta: f64,
    /// Minor/major axis ratio b/a in (0, 1].
    pub ratio: f64,
}

impl Rectification {
    pub fn from_ellipse(ellipse: &EllipseParams) -> Self {
        let ratio = if ellipse.a > 0.0 {
            (ellipse.b / ellipse.a).clamp(1e-3, 1.0)
        } else {
            1.0
        };
        Self {
            cx: ellipse.cx,
            cy: ellipse.cy,
            theta: ellipse.theta,
            ratio,
        }
    }

    /// A circle about a centre: no foreshortening.
    pub fn circle(cx: f64, cy: f64) -> Self {
        Self {
            cx,
            cy,
            theta: 0.0,
            ratio: 1.0,
        }
    }

    /// Image point → object-plane point (relative to the centre, pixels).
    pub fn to_plane(&self, x: f64, y: f64) -> (f64, f64) {
        let (s, c) = self.theta.sin_cos();
        let dx = x - self.cx;
        let dy = y - self.cy;
        // Into the ellipse's axes, stretch the minor axis, and back.
        let along = c * dx + s * dy;
        let across = (-s * dx + c * dy) / self.ratio;
        (c * along - s * across, s * along + c * across)
    }

    /// Object-plane point (relative to the centre) → image point.
    pub fn to_image(&self, u: f64, v: f64) -> (f64, f64) {
        self.image_of_turned(self.theta.sin_cos(), u, v)
    }

    /// [`Self::to_image`] with `theta`'s sin and cos given (callers that map many points
    /// work them out once).
    fn image_of_turned(&self, (s, c): (f64, f64), u: f64, v: f64) -> (f64, f64) {
        let along = c * u + s * v;
        let across = (-s * u + c * v) * self.ratio;
        (
            self.cx + c * along - s * across,
            self.cy + s * along + c * across,
        )
    }

    /// Angle (radians) of an image point about the centre, measured in the object's plane.
    pub fn plane_angle(&self, x: f64, y: f64) -> f64 {
        let (u, v) = self.to_plane(x, y);
        v.atan2(u)
    }

    /// The camera's tilt from the rotation axis implied by the foreshortening (degrees).
    pub fn view_angle_deg(&self) -> f64 {
        self.ratio.clamp(0.0, 1.0).acos().to_degrees()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn ellipse_points_map_onto_a_circle_of_the_major_radius() {
        let ellipse = EllipseParams {
            cx: 50.0,
            cy: 70.0,
            a: 40.0,
            b: 20.0,
            theta: 0.6,
        };
        let rect = Rectification::from_ellipse(&ellipse);
        for i in 0..12 {
            let t = i as f64 * PI / 6.0;
            let (s, c) = ellipse.theta.sin_cos();
            let (ex, ey) = (ellipse.a * t.cos(), ellipse.b * t.sin());
            let (x, y) = (ellipse.cx + c * ex - s * ey, ellipse.cy + s * ex + c * ey);
            let (u, v) = rect.to_plane(x, y);
            assert!((u.hypot(v) - 40.0).abs() < 1e-9);
            // The parametric angle is the object-plane angle, offset by the orientation.
            let expected = (t + ellipse.theta).rem_euclid(2.0 * PI);
            let got = v.atan2(u).rem_euclid(2.0 * PI);
            let diff = (got - expected + PI).rem_euclid(2.0 * PI) - PI;
            assert!(diff.abs() < 1e-9, "{t}: {got} vs {expected}");
        }
    }

    #[test]
    fn round_trip_is_identity() {
        let rect = Rectification {
            cx: -3.0,
            cy: 8.0,
            theta: -1.2,
            ratio: 0.35,
        };
        for &(x, y) in &[(0.0, 0.0), (10.0, -4.0), (123.4, 56.7)] {
            let (u, v) = rect.to_plane(x, y);
            let (bx, by) = rect.to_image(u, v);
            assert!((bx - x).abs() < 1e-9 && (by - y).abs() < 1e-9);
        }
    }

    #[test]
    fn equal_plane_steps_are_unequal_image_steps_when_tilted() {
        // At 60° tilt (ratio 0.5) a 90° plane step from the major axis lands on the minor
        // axis, at half the distance: rectification must report 90°.
        let rect = Rectification {
            cx: 0.0,
            cy: 0.0,
            theta: 0.0,
            ratio: 0.5,
        };
        let start = rect.plane_angle(10.0, 0.0);
        let end = rect.plane_angle(0.0, 5.0);
        assert!(((end - start).to_degrees() - 90.0).abs() < 1e-9);
        assert!((rect.view_angle_deg() - 60.0).abs() < 1e-9);
    }
}

/// Rectification under perspective: a circle seen by a pinhole camera images to an ellipse
/// whose centre is *not* the image of the circle's centre, and equal angles of the object are
/// unequal angles even after an affine stretch (the near side looks bigger). Knowing the
/// ellipse and the image of the rotation axis fixes the homography back to the object's
/// plane: the axis point's polar line with respect to the ellipse is the plane's vanishing
/// line; sending it to infinity leaves an ellipse centred on the axis, which the affine
/// [`Rectification`] then turns into a circle. With the axis at the ellipse's centre this is
/// exactly the affine rectification.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlaneMap {
    /// Origin of the local image coordinates the homography acts on (the ellipse's centre).
    origin: (f64, f64),
    /// The vanishing line (l1, l2, 1) in local coordinates: a local point p maps to p / (l·p).
    vanishing: (f64, f64),
    /// The affine rectification after the projective step (in local, projected coordinates).
    affine: Rectification,
    /// sin and cos of the affine step's axis angle: the map runs for every polar sample.
    axis_sin_cos: (f64, f64),
}

impl PlaneMap {
    /// The affine special case.
    pub fn affine(rect: Rectification) -> Self {
        Self {
            origin: (rect.cx, rect.cy),
            vanishing: (0.0, 0.0),
            affine: Rectification {
                cx: 0.0,
                cy: 0.0,
                ..rect
            },
            axis_sin_cos: rect.theta.sin_cos(),
        }
    }

    /// The map for an imaged circle `ellipse` whose centre images to `axis`; `None` when the
    /// axis point is not inside the ellipse.
    pub fn from_ellipse_and_axis(ellipse: &EllipseParams, axis: (f64, f64)) -> Option<Self> {
        let origin = (ellipse.cx, ellipse.cy);
        let local = EllipseParams {
            cx: 0.0,
            cy: 0.0,
            ..*ellipse
        };
        let conic = conic_matrix(&local);
        let c = nalgebra::Vector3::new(axis.0 - origin.0, axis.1 - origin.1, 1.0);
        // Inside the ellipse the conic is negative.
        if (c.transpose() * conic * c)[(0, 0)] >= 0.0 {
            return None;
        }
        let line = conic * c;
        if line[2].abs() < 1e-12 {
            return None;
        }
        let (l1, l2) = (line[0] / line[2], line[1] / line[2]);
        // Transform the conic by H = [[1,0,0],[0,1,0],[l1,l2,1]]: C' = H⁻ᵀ C H⁻¹.
        let h = nalgebra::Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, l1, l2, 1.0);
        let h_inv = h.try_inverse()?;
        let projected = h_inv.transpose() * conic * h_inv;
        let params = super::fit::conic_to_ellipse(&super::fit::Conic {
            a: projected[(0, 0)],
            b: 2.0 * projected[(0, 1)],
            c: projected[(1, 1)],
            d: 2.0 * projected[(0, 2)],
            e: 2.0 * projected[(1, 2)],
            f: projected[(2, 2)],
        })?;
        Some(Self {
            origin,
            vanishing: (l1, l2),
            affine: Rectification::from_ellipse(&params),
            axis_sin_cos: params.theta.sin_cos(),
        })
    }

    /// The image of the rotation axis.
    pub fn axis(&self) -> (f64, f64) {
        self.to_image(0.0, 0.0)
    }

    /// Semi-major axis of the projected ellipse, in the plane's pixels, for a ring of image
    /// radius `a` (the projective step changes the scale slightly).
    pub fn plane_radius(&self, ellipse: &EllipseParams) -> f64 {
        let (s, c) = ellipse.theta.sin_cos();
        let edge = (ellipse.cx + c * ellipse.a, ellipse.cy + s * ellipse.a);
        let opposite = (ellipse.cx - c * ellipse.a, ellipse.cy - s * ellipse.a);
        let (u1, v1) = self.to_plane(edge.0, edge.1);
        let (u2, v2) = self.to_plane(opposite.0, opposite.1);
        0.5 * (u1.hypot(v1) + u2.hypot(v2))
    }

    /// Image point → object-plane point relative to the axis.
    pub fn to_plane(&self, x: f64, y: f64) -> (f64, f64) {
        let (lx, ly) = (x - self.origin.0, y - self.origin.1);
        let w = self.vanishing.0 * lx + self.vanishing.1 * ly + 1.0;
        self.affine.to_plane(lx / w, ly / w)
    }

    /// Object-plane point relative to the axis → image point.
    pub fn to_image(&self, u: f64, v: f64) -> (f64, f64) {
        let (px, py) = self.affine.image_of_turned(self.axis_sin_cos, u, v);
        // Invert p' = p / (l·p + 1): p = p' / (1 − l·p').
        let w = 1.0 - (self.vanishing.0 * px + self.vanishing.1 * py);
        (self.origin.0 + px / w, self.origin.1 + py / w)
    }

    /// The camera's tilt from the rotation axis implied by the foreshortening (degrees).
    pub fn view_angle_deg(&self) -> f64 {
        self.affine.view_angle_deg()
    }
}

/// The symmetric 3×3 matrix of an ellipse's conic (negative inside).
fn conic_matrix(e: &EllipseParams) -> nalgebra::Matrix3<f64> {
    let (s, c) = e.theta.sin_cos();
    let t = nalgebra::Matrix3::new(
        c,
        s,
        -(c * e.cx + s * e.cy),
        -s,
        c,
        s * e.cx - c * e.cy,
        0.0,
        0.0,
        1.0,
    );
    let d = nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(
        1.0 / (e.a * e.a),
        1.0 / (e.b * e.b),
        -1.0,
    ));
    t.transpose() * d * t
}

#[cfg(test)]
mod perspective_tests {
    use super::*;
    use std::f64::consts::PI;

    /// A pinhole view of the circle of radius 1 in the plane z = 0, camera tilted by 50°.
    fn project(u: f64, v: f64) -> (f64, f64) {
        let tilt = 50f64.to_radians();
        let (s, c) = tilt.sin_cos();
        // Camera at distance 3 looking at the origin, rotated about the x axis.
        let (x, y, z) = (u, v * c, 3.0 + v * s);
        (400.0 * x / z + 320.0, 400.0 * y / z + 240.0)
    }

    #[test]
    fn undoes_a_pinhole_view_of_a_circle_exactly() {
        let points: Vec<(f64, f64)> = (0..36)
            .map(|i| {
                let a = i as f64 * PI / 18.0;
                project(a.cos(), a.sin())
            })
            .collect();
        let ellipse = super::super::fit::fit_ellipse(&points).unwrap();
        let axis = project(0.0, 0.0);
        // The imaged centre is not the ellipse's centre…
        assert!((axis.1 - ellipse.cy).abs() > 1.0);
        let map = PlaneMap::from_ellipse_and_axis(&ellipse, axis).unwrap();
        let (ax, ay) = map.axis();
        assert!((ax - axis.0).abs() < 1e-6 && (ay - axis.1).abs() < 1e-6);
        // …and with it, equal object angles become equal plane angles.
        let angles: Vec<f64> = points
            .iter()
            .map(|&(x, y)| {
                let (u, v) = map.to_plane(x, y);
                v.atan2(u)
            })
            .collect();
        for pair in angles.windows(2) {
            let step = (pair[1] - pair[0]).rem_euclid(2.0 * PI);
            assert!((step - PI / 18.0).abs() < 1e-6, "{step}");
        }
        // Round trip.
        let (u, v) = map.to_plane(300.0, 250.0);
        let (x, y) = map.to_image(u, v);
        assert!((x - 300.0).abs() < 1e-9 && (y - 250.0).abs() < 1e-9);
    }

    #[test]
    fn with_the_axis_at_the_centre_it_is_the_affine_map() {
        let ellipse = EllipseParams {
            cx: 100.0,
            cy: 80.0,
            a: 50.0,
            b: 30.0,
            theta: 0.3,
        };
        let projective = PlaneMap::from_ellipse_and_axis(&ellipse, (100.0, 80.0)).unwrap();
        let affine = Rectification::from_ellipse(&ellipse);
        for &(x, y) in &[(120.0, 90.0), (70.0, 60.0)] {
            let (u1, v1) = projective.to_plane(x, y);
            let (u2, v2) = affine.to_plane(x, y);
            assert!((u1 - u2).abs() < 1e-9 && (v1 - v2).abs() < 1e-9);
        }
        assert!(PlaneMap::from_ellipse_and_axis(&ellipse, (300.0, 80.0)).is_none());
    }
}
