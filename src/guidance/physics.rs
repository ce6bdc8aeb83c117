//! The physics of filming a spinning object, as small pure functions.
//!
//! Units are in the names: `_px` pixels, `_s` seconds, `_deg` degrees, `rpm` revolutions per
//! minute, `fps` frames per second. A speed is a magnitude; callers pass `rpm ≥ 0`.

use std::f64::consts::PI;

/// Length in pixels of the smear a point on the rim draws during one exposure.
///
/// The angular speed is ω = 2π·rpm/60 rad/s, so during an exposure of t seconds a point at
/// radius r moves along an arc of length r·ω·t = 2π·r·(rpm/60)·t.
pub fn rim_blur_px(radius_px: f64, rpm: f64, exposure_s: f64) -> f64 {
    2.0 * PI * radius_px * (rpm / 60.0) * exposure_s
}

/// The longest exposure (s) that keeps the rim blur at or below `max_blur_px`:
/// t = blur / (2π·r·rpm/60). Infinite for a still object or a zero radius.
pub fn max_exposure_for_blur_s(radius_px: f64, rpm: f64, max_blur_px: f64) -> f64 {
    let rim_speed_px_per_s = 2.0 * PI * radius_px * (rpm / 60.0);
    if rim_speed_px_per_s <= 0.0 {
        f64::INFINITY
    } else {
        max_blur_px / rim_speed_px_per_s
    }
}

/// The fastest speed whose rim blur stays at or below `max_blur_px` for an exposure:
/// rpm = 60·blur / (2π·r·t). Infinite for a zero exposure or radius.
pub fn max_rpm_for_blur(radius_px: f64, exposure_s: f64, max_blur_px: f64) -> f64 {
    let px_per_rev_per_s = 2.0 * PI * radius_px * exposure_s;
    if px_per_rev_per_s <= 0.0 {
        f64::INFINITY
    } else {
        60.0 * max_blur_px / px_per_rev_per_s
    }
}

/// Rotation between two consecutive frames: 360°·(rpm/60)/fps = 6·rpm/fps degrees.
pub fn rotation_per_frame_deg(rpm: f64, fps: f64) -> f64 {
    6.0 * rpm / fps
}

/// The speed from which an object with `symmetry` identical arms aliases at `fps`.
///
/// Such an object looks the same after 360°/k, so a frame pair only tells the rotation modulo
/// 360°/k. Without knowing the direction, a per-frame rotation is unambiguous only while it is
/// below half of that period: 6·rpm/fps < (360/k)/2, i.e. rpm < fps·60/(2k) = 30·fps/k.
/// For k = 1 this is the thesis's Nyquist limit (§4.10): 30·f RPM at f fps.
/// The limit itself is already ambiguous (a half-period step can be either direction).
pub fn aliasing_limit_rpm(fps: f64, symmetry: u32) -> f64 {
    30.0 * fps / f64::from(symmetry.max(1))
}

/// The signed speed an appearance-based measurement sees for `true_rpm`: the true speed folded
/// into (−P/2, P/2] with period P = 60·fps/k (the speed at which the object turns one
/// symmetry period per frame). Negative means it appears to turn backwards.
pub fn apparent_rpm(true_rpm: f64, fps: f64, symmetry: u32) -> f64 {
    let period = 2.0 * aliasing_limit_rpm(fps, symmetry);
    let folded = true_rpm.rem_euclid(period);
    if folded > period / 2.0 {
        folded - period
    } else {
        folded
    }
}

/// Standard deviation (°/s) of the least-squares slope of `frames` angle samples spaced 1/fps
/// apart, each with independent noise of standard deviation `noise_deg`.
///
/// For a line fit, Var(slope) = σ² / Σ(tᵢ − t̄)². With N samples spaced Δ = 1/fps,
/// Σ(tᵢ − t̄)² = Δ²·N(N² − 1)/12, so σ_slope = σ·fps·√(12 / (N(N² − 1))).
/// Fewer than two frames have no slope: the result is infinite.
pub fn slope_sd_deg_per_s(noise_deg: f64, fps: f64, frames: u64) -> f64 {
    if frames < 2 {
        return f64::INFINITY;
    }
    let n = frames as f64;
    noise_deg * fps * (12.0 / (n * (n * n - 1.0))).sqrt()
}

/// The fewest frames whose slope fit reaches `target_sd_deg_per_s`: the smallest N with
/// N(N² − 1) ≥ 12·(σ·fps / target)², from [`slope_sd_deg_per_s`].
pub fn frames_for_slope_precision(noise_deg: f64, fps: f64, target_sd_deg_per_s: f64) -> u64 {
    let needed = 12.0 * (noise_deg * fps / target_sd_deg_per_s).powi(2);
    // N(N² − 1) < N³, so the cube root is a lower bound; step up from there.
    let mut n = (needed.cbrt().floor() as u64).max(2);
    while {
        let x = n as f64;
        x * (x * x - 1.0) < needed
    } {
        n += 1;
    }
    n
}

/// What sets a minimum clip length.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClipLimit {
    /// Enough turns of the slowest expected speed.
    Turns,
    /// The slope fit's precision at the slowest expected speed.
    Precision,
    /// A floor on the number of frames.
    Frames,
}

/// What a clip must contain for one measurement.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClipRequirement {
    pub min_frames: u64,
    /// `min_frames / fps`: the clip's length as a container reports it.
    pub min_duration_s: f64,
    pub limited_by: ClipLimit,
}

/// What the clip must achieve, for [`min_clip`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClipGoal {
    /// Whole (or fractional) turns the slowest speed must make between first and last frame.
    pub turns: f64,
    /// Target standard deviation of the speed as a fraction of it (0.005 = 0.5 %).
    pub relative_precision: f64,
    /// Per-frame noise of the measured cumulative angle, degrees.
    pub angle_noise_deg: f64,
    pub min_frames: u64,
}

/// The shortest clip of a speed `rpm` (> 0) at `fps` that meets `goal`.
///
/// - Turns: N frames span (N − 1)/fps seconds, during which the object turns rpm/60 per second,
///   so N ≥ 1 + turns·60·fps/rpm.
/// - Precision: the slope is ω = 6·rpm °/s; its standard deviation must not exceed
///   relative_precision·ω (see [`frames_for_slope_precision`]).
/// - Frames: N ≥ min_frames.
///
/// The largest of the three wins; the slowest expected speed is the one to pass, since it needs
/// the most frames for both turns and relative precision.
pub fn min_clip(rpm: f64, fps: f64, goal: &ClipGoal) -> ClipRequirement {
    let for_turns = 1 + (goal.turns * 60.0 * fps / rpm).ceil() as u64;
    let target_sd = goal.relative_precision * 6.0 * rpm;
    let for_precision = frames_for_slope_precision(goal.angle_noise_deg, fps, target_sd);
    let (min_frames, limited_by) = [
        (goal.min_frames, ClipLimit::Frames),
        (for_precision, ClipLimit::Precision),
        (for_turns, ClipLimit::Turns),
    ]
    .into_iter()
    .fold((0, ClipLimit::Frames), |best, next| {
        if next.0 > best.0 { next } else { best }
    });
    ClipRequirement {
        min_frames,
        min_duration_s: min_frames as f64 / fps,
        limited_by,
    }
}

/// Calibration constant C of the incident-light exposure equation N²/t = E·S/C for a flat
/// receptor (ISO 2720 allows 240–400; 250 is the usual choice).
pub const INCIDENT_LIGHT_CALIBRATION: f64 = 250.0;

/// The ISO·seconds product that exposes a mid-grey subject correctly under `lux` of incident
/// light through an f/`f_number` lens: from N²/t = E·S/C, S·t = C·N²/E.
///
/// Phone ISO figures are only roughly calibrated, so treat the result as ±1 stop; a reading the
/// camera's own auto-exposure made of the scene (ISO × exposure time) is better when available.
pub fn iso_seconds_for_lux(lux: f64, f_number: f64) -> f64 {
    INCIDENT_LIGHT_CALIBRATION * f_number * f_number / lux
}

/// The illuminance (lux) needed for a correct exposure at `iso` and `exposure_s`: E = C·N²/(S·t).
pub fn lux_for_exposure(iso: f64, exposure_s: f64, f_number: f64) -> f64 {
    INCIDENT_LIGHT_CALIBRATION * f_number * f_number / (iso * exposure_s)
}

/// An ISO picked for an exposure time, and how far from the target brightness it leaves the
/// picture.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IsoChoice {
    pub iso: f64,
    /// log2(achieved / needed ISO·s): 0 is on target, −1 is half as bright, +1 twice as bright.
    pub stops: f64,
}

/// Keeps the brightness of a reference exposure at a new exposure time.
///
/// Brightness is proportional to ISO·t, so the ISO that matches the reference is
/// `reference_iso_seconds / exposure_s`, clamped to the sensor's range; a clamped ISO leaves the
/// picture log2(iso·t / reference) stops off.
pub fn balance_iso(
    reference_iso_seconds: f64,
    exposure_s: f64,
    iso_range: (f64, f64),
) -> IsoChoice {
    let needed = reference_iso_seconds / exposure_s;
    let iso = needed.clamp(iso_range.0, iso_range.1);
    IsoChoice {
        iso,
        stops: (iso / needed).log2(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(actual: f64, expected: f64, tolerance: f64) {
        assert!(
            (actual - expected).abs() <= tolerance,
            "{actual} is not within {tolerance} of {expected}"
        );
    }

    #[test]
    fn rim_blur_is_the_arc_swept_during_the_exposure() {
        // 600 RPM = 10 rev/s; at r = 100 px the rim moves 2π·100·10 px/s; 1 ms gives 2π px.
        close(rim_blur_px(100.0, 600.0, 0.001), 2.0 * PI, 1e-12);
        // The thesis phone: 1/15000 s (66 666 ns), a 540 px disc at 190 RPM:
        // 2π·540·(190/60)·66666e-9 = 0.71628 px.
        close(rim_blur_px(540.0, 190.0, 66_666e-9), 0.716276, 1e-6);
        assert_eq!(rim_blur_px(100.0, 0.0, 0.01), 0.0);
    }

    #[test]
    fn blur_limits_invert_the_blur_formula() {
        // 2 px at r = 100 px and 600 RPM: t = 2 / (2π·100·10) = 1/(1000π) s = 318.31 µs.
        close(max_exposure_for_blur_s(100.0, 600.0, 2.0), 3.18310e-4, 1e-9);
        // 2π px of blur in 1 ms at r = 100 px is exactly 600 RPM.
        close(max_rpm_for_blur(100.0, 0.001, 2.0 * PI), 600.0, 1e-9);
        // 3-arm spinner, r = 200 px, 400 RPM, 2 px: t = 2 / (2π·200·400/60) = 238.73 µs.
        close(
            max_exposure_for_blur_s(200.0, 400.0, 2.0),
            2.387324e-4,
            1e-9,
        );
        assert_eq!(max_exposure_for_blur_s(200.0, 0.0, 2.0), f64::INFINITY);
        assert_eq!(max_rpm_for_blur(200.0, 0.0, 2.0), f64::INFINITY);
    }

    #[test]
    fn aliasing_limit_is_half_a_symmetry_period_per_frame() {
        // Thesis §4.10: 30·f RPM for an object without symmetry.
        assert_eq!(aliasing_limit_rpm(30.0, 1), 900.0);
        // 3 arms repeat every 120°, half of it is 60° per frame = 300 RPM at 30 fps.
        assert_eq!(aliasing_limit_rpm(30.0, 3), 300.0);
        assert_eq!(aliasing_limit_rpm(60.0, 2), 900.0);
        assert_eq!(aliasing_limit_rpm(240.0, 3), 2400.0);
        // 0 arms is not a thing; it means "no symmetry".
        assert_eq!(aliasing_limit_rpm(30.0, 0), 900.0);
        // At the limit the per-frame rotation is exactly half the period: 60° for 3 arms.
        close(rotation_per_frame_deg(300.0, 30.0), 60.0, 1e-12);
        close(rotation_per_frame_deg(190.0, 30.0), 38.0, 1e-12);
    }

    #[test]
    fn aliased_speeds_fold_into_the_base_band() {
        // 3 arms at 30 fps: period 600 RPM. 400 RPM turns 80° a frame, which looks like −40°:
        // −200 RPM, backwards.
        close(apparent_rpm(400.0, 30.0, 3), -200.0, 1e-9);
        close(apparent_rpm(250.0, 30.0, 3), 250.0, 1e-9);
        // A whole period per frame looks still: the classic wagon-wheel effect.
        close(apparent_rpm(600.0, 30.0, 3), 0.0, 1e-9);
        // 3000 RPM at 30 fps for 3 arms: 3000 mod 600 = 0 → looks still.
        close(apparent_rpm(3000.0, 30.0, 3), 0.0, 1e-9);
        // No symmetry at 30 fps: period 1800; 1000 RPM looks like −800 RPM.
        close(apparent_rpm(1000.0, 30.0, 1), -800.0, 1e-9);
        close(apparent_rpm(900.0, 30.0, 1), 900.0, 1e-9);
    }

    #[test]
    fn slope_precision_follows_the_least_squares_formula() {
        // Two frames: the slope is (θ₂ − θ₁)·fps, whose sd is σ·√2·fps.
        close(slope_sd_deg_per_s(1.0, 10.0, 2), 10.0 * 2f64.sqrt(), 1e-12);
        // Three frames: Σ(t − t̄)² = 2Δ², sd = σ/(Δ√2) = σ·fps/√2.
        close(slope_sd_deg_per_s(1.0, 10.0, 3), 10.0 / 2f64.sqrt(), 1e-12);
        // 30 frames at 30 fps, σ = 1°: 30·√(12/(30·899)) = 0.63281 °/s.
        close(slope_sd_deg_per_s(1.0, 30.0, 30), 0.632807, 1e-6);
        assert_eq!(slope_sd_deg_per_s(1.0, 30.0, 1), f64::INFINITY);
    }

    #[test]
    fn frames_for_precision_is_the_smallest_sufficient_count() {
        // σ = 1°, 30 fps, 0.3 °/s: N(N²−1) ≥ 12·100² = 120 000; 49·2400 = 117 600 is short,
        // 50·2499 = 124 950 is enough.
        assert_eq!(frames_for_slope_precision(1.0, 30.0, 0.3), 50);
        // A loose target still needs two frames for a slope.
        assert_eq!(frames_for_slope_precision(1.0, 30.0, 1e6), 2);
    }

    #[test]
    fn min_clip_takes_the_strictest_requirement() {
        let goal = ClipGoal {
            turns: 1.0,
            relative_precision: 0.005,
            angle_noise_deg: 1.0,
            min_frames: 30,
        };
        // 10 RPM at 30 fps: one turn takes 6 s = 180 frame intervals → 181 frames; precision
        // needs 50 (0.5 % of 60 °/s is 0.3 °/s, see above); the floor is 30.
        let slow = min_clip(10.0, 30.0, &goal);
        assert_eq!(slow.min_frames, 181);
        close(slow.min_duration_s, 181.0 / 30.0, 1e-12);
        assert_eq!(slow.limited_by, ClipLimit::Turns);

        // 100 RPM at 30 fps with 0.1 %: a turn needs 1 + 18 = 19 frames; 0.1 % of 600 °/s is
        // 0.6 °/s → N(N²−1) ≥ 12·50² = 30 000: 31·960 = 29 760 is short, 32·1023 = 32 736.
        let precise = min_clip(
            100.0,
            30.0,
            &ClipGoal {
                relative_precision: 0.001,
                ..goal
            },
        );
        assert_eq!(precise.min_frames, 32);
        assert_eq!(precise.limited_by, ClipLimit::Precision);

        // 600 RPM at 30 fps: a turn is 3 frames, precision 0.5 % of 3600 °/s is easy: floor.
        let fast = min_clip(600.0, 30.0, &goal);
        assert_eq!(fast.min_frames, 30);
        assert_eq!(fast.limited_by, ClipLimit::Frames);
    }

    #[test]
    fn light_and_iso_follow_the_exposure_equation() {
        // 1000 lux at f/2: S·t = 250·4/1000 = 1 ISO·s, i.e. ISO 100 at 1/100 s.
        close(iso_seconds_for_lux(1000.0, 2.0), 1.0, 1e-12);
        close(lux_for_exposure(100.0, 0.01, 2.0), 1000.0, 1e-9);
        // The thesis's spinner runs: ISO 1687 at 66 666 ns is 0.11245 ISO·s; keeping that at
        // 1/1000 s needs ISO 112.45.
        let kept = balance_iso(1687.0 * 66_666e-9, 0.001, (50.0, 3200.0));
        close(kept.iso, 112.465, 1e-3);
        close(kept.stops, 0.0, 1e-12);
    }

    #[test]
    fn clamped_iso_reports_the_stops_lost() {
        // 1 ISO·s at 1 ms needs ISO 1000; a sensor topping out at 800 is log2(0.8) = −0.32 stop.
        let short = balance_iso(1.0, 0.001, (100.0, 800.0));
        assert_eq!(short.iso, 800.0);
        close(short.stops, -0.321928, 1e-6);
        // 1 ISO·s at 1/25 s needs ISO 25; the floor of 100 is two stops too bright.
        let bright = balance_iso(1.0, 0.04, (100.0, 800.0));
        assert_eq!(bright.iso, 100.0);
        close(bright.stops, 2.0, 1e-12);
    }
}
