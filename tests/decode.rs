//! The decode stage against real files: synthetic clips written by `spinrate::synth` and clips
//! made or altered with the ffmpeg CLI (rotation tags, dropped and frozen frames, other
//! codecs and containers, damaged files).

use std::path::{Path, PathBuf};
use std::process::Command;

use spinrate::engine::decode::{self, DecodeRequest, DecodedClip};
use spinrate::engine::{DecodeLimits, EngineError, Roi, TimeWindow};
use spinrate::synth::{self, Pattern, SynthSpec};

fn run_ffmpeg(args: &[&str]) {
    let output = Command::new("ffmpeg")
        .args(["-hide_banner", "-nostdin", "-loglevel", "error", "-y"])
        .args(args)
        .output()
        .expect("the ffmpeg CLI is installed (scripts/setup.sh)");
    assert!(
        output.status.success(),
        "ffmpeg {args:?} failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
}

fn ffprobe(args: &[&str], path: &Path) -> String {
    let output = Command::new("ffprobe")
        .args(["-v", "error"])
        .args(args)
        .arg(path)
        .output()
        .expect("ffprobe is installed with ffmpeg");
    assert!(
        output.status.success(),
        "ffprobe failed on {}",
        path.display()
    );
    String::from_utf8(output.stdout).unwrap()
}

fn has_encoder(name: &str) -> bool {
    let output = Command::new("ffmpeg")
        .args(["-hide_banner", "-encoders"])
        .output()
        .expect("the ffmpeg CLI is installed");
    String::from_utf8_lossy(&output.stdout)
        .lines()
        .any(|line| line.split_whitespace().nth(1) == Some(name))
}

fn small_spec() -> SynthSpec {
    SynthSpec {
        width: 160,
        height: 120,
        frames: 30,
        ..SynthSpec::default()
    }
}

fn write(dir: &Path, name: &str, spec: &SynthSpec) -> PathBuf {
    let path = dir.join(name);
    synth::write_clip(spec, &path).expect("synthetic clip encodes");
    path
}

fn decode_all(path: &Path) -> DecodedClip {
    decode::decode(path, &DecodeLimits::default(), &DecodeRequest::default()).expect("decodes")
}

fn decode_err(path: &Path, limits: &DecodeLimits, request: &DecodeRequest) -> EngineError {
    match decode::decode(path, limits, request) {
        Ok(clip) => panic!(
            "{} decoded to {} frames; expected an error",
            path.display(),
            clip.frames.len()
        ),
        Err(error) => error,
    }
}

fn assert_times_match_spec(clip: &DecodedClip, spec: &SynthSpec) {
    assert_eq!(clip.frames.len(), spec.frames);
    for (index, frame) in clip.frames.iter().enumerate() {
        let expected = synth::frame_time(spec, index);
        assert!(
            (frame.t_s - expected).abs() < 1e-9,
            "frame {index}: t = {} s, expected {expected} s",
            frame.t_s
        );
    }
}

/// Centroid of the pixels brighter than `threshold` in a grey plane.
fn bright_centroid(clip: &DecodedClip, threshold: f32) -> (f64, f64) {
    let gray = &clip.frames[0].gray;
    let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
    for y in 0..gray.height {
        for x in 0..gray.width {
            if gray.get(x, y) > threshold {
                sx += x as f64;
                sy += y as f64;
                n += 1.0;
            }
        }
    }
    assert!(n > 0.0, "no bright pixels");
    (sx / n, sy / n)
}

#[test]
fn thirty_and_twenty_five_fps_clips_keep_every_frame_and_timestamp() {
    let dir = tempfile::tempdir().unwrap();
    for fps in [30.0, 25.0] {
        let spec = SynthSpec {
            fps,
            ..small_spec()
        };
        let path = write(dir.path(), &format!("steady{fps}.mp4"), &spec);
        let clip = decode_all(&path);
        assert_times_match_spec(&clip, &spec);
        let info = &clip.reading.info;
        assert_eq!(info.frame_count, 30);
        assert!(
            (info.measured_fps - fps).abs() < 1e-6,
            "measured {}",
            info.measured_fps
        );
        assert!((info.nominal_fps.unwrap() - fps).abs() < 0.01);
        assert_eq!((info.width, info.height, info.rotation_deg), (160, 120, 0));
        assert_eq!(
            (info.codec.as_str(), info.container.as_str()),
            ("h264", "mp4")
        );
        assert_eq!((info.dropped_frames, info.duplicated_frames), (0, 0));
        assert!(
            (info.duration_s - 30.0 / fps).abs() < 0.05,
            "duration {}",
            info.duration_s
        );
        assert!(clip.reading.notes.is_empty(), "{:?}", clip.reading.notes);
        // Small pictures are not upscaled.
        assert_eq!(clip.reading.scale, 1.0);
        assert_eq!(
            (clip.frames[0].width(), clip.frames[0].height()),
            (160, 120)
        );
        assert_eq!(clip.reading.preview_rgb.rgb.len(), 160 * 120 * 3);

        let probed = decode::probe(&path, &DecodeLimits::default()).unwrap();
        assert_eq!(probed, clip.reading.info);
    }

    // A clip from the ffmpeg CLI's own test source at 25 fps.
    let path = dir.path().join("testsrc25.mp4");
    run_ffmpeg(&[
        "-f",
        "lavfi",
        "-i",
        "testsrc2=s=176x144:r=25:d=2",
        "-c:v",
        "libx264",
        "-pix_fmt",
        "yuv420p",
        path.to_str().unwrap(),
    ]);
    let clip = decode_all(&path);
    assert_eq!(clip.frames.len(), 50);
    for (index, frame) in clip.frames.iter().enumerate() {
        assert!((frame.t_s - index as f64 * 0.04).abs() < 1e-6);
    }
    assert!((clip.reading.info.measured_fps - 25.0).abs() < 1e-6);
}

#[test]
fn variable_frame_rate_timestamps_are_honoured() {
    let dir = tempfile::tempdir().unwrap();
    let spec = SynthSpec {
        frames: 40,
        timestamp_jitter_frac: 0.2,
        ..small_spec()
    };
    let path = write(dir.path(), "vfr.mp4", &spec);
    // The encoded presentation timestamps are exactly the renderer's, tick for tick.
    let listed = ffprobe(
        &[
            "-select_streams",
            "v",
            "-show_entries",
            "frame=pts",
            "-of",
            "csv=p=0",
        ],
        &path,
    );
    // One line per frame; ffprobe may append side-data fields after the pts.
    let mut pts: Vec<i64> = listed
        .lines()
        .filter_map(|line| line.split(',').next())
        .filter(|field| !field.trim().is_empty())
        .map(|field| field.trim().parse().unwrap())
        .collect();
    pts.sort_unstable();
    let expected: Vec<i64> = (0..spec.frames)
        .map(|i| synth::frame_pts(&spec, i))
        .collect();
    assert_eq!(pts.iter().map(|p| p - pts[0]).collect::<Vec<_>>(), expected);

    let clip = decode_all(&path);
    assert_times_match_spec(&clip, &spec);
    // No interval reaches 1.5 × the median (jitter 0.2), so every one counts in the mean rate.
    let intervals: Vec<f64> = expected
        .windows(2)
        .map(|w| (w[1] - w[0]) as f64 / 90_000.0)
        .collect();
    let mean = intervals.iter().sum::<f64>() / intervals.len() as f64;
    assert!((clip.reading.info.measured_fps - 1.0 / mean).abs() < 1e-6);
    let shortest = intervals.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(shortest < 0.9 / 30.0, "jitter too small to test anything");
    assert_eq!(clip.reading.info.dropped_frames, 0);
}

/// A 160×96 black clip with a white block in the top-left corner, tagged with a rotation.
fn corner_block_clip(dir: &Path, rotate_tag: i32) -> PathBuf {
    let plain = dir.join("corner.mp4");
    if !plain.exists() {
        run_ffmpeg(&[
            "-f",
            "lavfi",
            "-i",
            "color=black:s=160x96:r=30:d=0.5,drawbox=x=0:y=0:w=40:h=24:color=white:t=fill",
            "-c:v",
            "libx264",
            "-pix_fmt",
            "yuv420p",
            plain.to_str().unwrap(),
        ]);
    }
    let tagged = dir.join(format!("corner{rotate_tag}.mp4"));
    let tag = format!("rotate={rotate_tag}");
    run_ffmpeg(&[
        "-i",
        plain.to_str().unwrap(),
        "-c",
        "copy",
        "-metadata:s:v",
        &tag,
        tagged.to_str().unwrap(),
    ]);
    tagged
}

#[test]
fn rotation_metadata_turns_frames_upright() {
    let dir = tempfile::tempdir().unwrap();
    for rotate_tag in [90, 180, 270] {
        let path = corner_block_clip(dir.path(), rotate_tag);
        // FFmpeg reports the display matrix counter-clockwise; ours is clockwise.
        let listed = ffprobe(
            &[
                "-show_entries",
                "stream_side_data=rotation",
                "-of",
                "csv=p=0",
            ],
            &path,
        );
        let ccw: i32 = listed.trim().trim_matches(',').parse().unwrap();
        let clockwise = (-ccw).rem_euclid(360);
        let clip = decode_all(&path);
        assert_eq!(
            clip.reading.info.rotation_deg, clockwise,
            "tag rotate={rotate_tag}"
        );
        let (width, height) = if clockwise == 180 {
            (160, 96)
        } else {
            (96, 160)
        };
        assert_eq!(
            (clip.reading.info.width, clip.reading.info.height),
            (width, height)
        );
        assert_eq!(
            (clip.frames[0].width(), clip.frames[0].height()),
            (width as usize, height as usize)
        );
        // Where a viewer sees the block that the coded picture has top-left.
        let (cx, cy) = bright_centroid(&clip, 128.0);
        let expected = match clockwise {
            90 => (width as f64 - 12.5, 19.5),
            180 => (width as f64 - 20.5, height as f64 - 12.5),
            270 => (11.5, height as f64 - 20.5),
            other => panic!("unexpected rotation {other}"),
        };
        assert!(
            (cx - expected.0).abs() < 1.5 && (cy - expected.1).abs() < 1.5,
            "{clockwise}°: block at ({cx:.1}, {cy:.1}), expected {expected:?}"
        );
        assert_eq!(clip.reading.preview_rgb.width, width);
    }
    // FFmpeg's own player logic (autorotate) agrees on the 5.1 `rotate=90` tag: it shows the
    // coded picture turned 270° clockwise, block at the bottom left.
    let path = dir.path().join("corner90.mp4");
    let output = Command::new("ffmpeg")
        .args(["-v", "error", "-i"])
        .arg(&path)
        .args(["-frames:v", "1", "-f", "rawvideo", "-pix_fmt", "gray", "-"])
        .output()
        .unwrap();
    let shown = output.stdout;
    assert_eq!(shown.len(), 96 * 160);
    assert!(shown[150 * 96 + 10] > 200 && shown[10 * 96 + 85] < 50);
    assert_eq!(decode_all(&path).reading.info.rotation_deg, 270);
}

#[test]
fn window_returns_only_its_frames_and_still_reports_the_whole_clip() {
    let dir = tempfile::tempdir().unwrap();
    let spec = SynthSpec {
        frames: 60,
        ..small_spec()
    };
    let path = write(dir.path(), "window.mp4", &spec);
    let request = DecodeRequest {
        window: Some(TimeWindow::new(0.5, 1.0).unwrap()),
        ..DecodeRequest::default()
    };
    let clip = decode::decode(&path, &DecodeLimits::default(), &request).unwrap();
    let times: Vec<f64> = clip.frames.iter().map(|f| f.t_s).collect();
    assert_eq!(times.len(), 16, "{times:?}");
    assert!((times[0] - 0.5).abs() < 1e-9 && (times[15] - 1.0).abs() < 1e-9);
    assert_eq!(clip.reading.info.frame_count, 60);
    assert!((clip.reading.info.measured_fps - 30.0).abs() < 1e-6);
    assert!((clip.reading.info.duration_s - 2.0).abs() < 0.05);

    let beyond = DecodeRequest {
        window: Some(TimeWindow::new(5.0, 6.0).unwrap()),
        ..DecodeRequest::default()
    };
    let error = decode_err(&path, &DecodeLimits::default(), &beyond);
    assert_eq!(error.code(), "invalid_options", "{error}");
}

#[test]
fn roi_crops_in_display_pixels_and_scales_down() {
    let dir = tempfile::tempdir().unwrap();
    let spec = SynthSpec {
        width: 320,
        height: 240,
        frames: 3,
        pattern: Pattern::Markers { arms: 3, seed: 4 },
        ..SynthSpec::default()
    };
    let path = write(dir.path(), "roi.mp4", &spec);
    let full = decode_all(&path);
    assert_eq!(
        (full.frames[0].width(), full.frames[0].height()),
        (320, 240)
    );

    // Odd corner: aligned down to the chroma grid, which `origin` reports.
    let request = DecodeRequest {
        roi: Some(Roi {
            x: 101,
            y: 51,
            width: 159,
            height: 119,
        }),
        max_working_side: 80,
        ..DecodeRequest::default()
    };
    let clip = decode::decode(&path, &DecodeLimits::default(), &request).unwrap();
    assert_eq!(clip.reading.origin, (100.0, 50.0));
    assert!(
        (clip.reading.scale - 0.5).abs() < 1e-9,
        "scale {}",
        clip.reading.scale
    );
    let frame = &clip.frames[0];
    assert_eq!((frame.width(), frame.height()), (80, 60));
    // Same content as the full picture, at the mapped positions.
    let mut error = 0.0;
    for y in 2..58 {
        for x in 2..78 {
            let (dx, dy) = clip.reading.to_display(x as f64, y as f64);
            let reference = full.frames[0].gray.sample(dx, dy).unwrap();
            error += (frame.gray.get(x, y) - reference).abs() as f64;
        }
    }
    let mean_error = error / (56.0 * 76.0);
    assert!(
        mean_error < 6.0,
        "ROI content differs from the full frame by {mean_error}"
    );
    let (wx, wy) = clip.reading.to_working(150.0, 100.0);
    let (back_x, back_y) = clip.reading.to_display(wx, wy);
    assert!((back_x - 150.0).abs() < 1e-9 && (back_y - 100.0).abs() < 1e-9);

    // The marker (red excess at 0.62 R right of the centre) shows in chroma[1] = R − Y.
    let (cx, cy) = spec.centre_px();
    let marker = (cx + 0.62 * spec.radius_px(), cy);
    let r_minus_y = full.frames[0].chroma(1);
    assert!(r_minus_y.sample(marker.0, marker.1).unwrap() > 30.0);
    assert!(
        r_minus_y
            .sample(cx - 0.62 * spec.radius_px(), cy)
            .unwrap()
            .abs()
            < 15.0
    );

    // Outside the picture: a clear options error, before decoding.
    let outside = DecodeRequest {
        roi: Some(Roi {
            x: 200,
            y: 0,
            width: 160,
            height: 100,
        }),
        ..DecodeRequest::default()
    };
    let error = decode_err(&path, &DecodeLimits::default(), &outside);
    assert_eq!(error.code(), "invalid_options", "{error}");
}

#[test]
fn roi_on_a_rotated_clip_is_in_display_pixels() {
    let dir = tempfile::tempdir().unwrap();
    // Shown 270° clockwise: 96×160, block at the bottom left (x 0..24, y 120..160).
    let path = corner_block_clip(dir.path(), 90);
    let request = DecodeRequest {
        roi: Some(Roi {
            x: 0,
            y: 100,
            width: 48,
            height: 60,
        }),
        ..DecodeRequest::default()
    };
    let clip = decode::decode(&path, &DecodeLimits::default(), &request).unwrap();
    assert_eq!(clip.reading.origin, (0.0, 100.0));
    assert_eq!((clip.frames[0].width(), clip.frames[0].height()), (48, 60));
    let (cx, cy) = bright_centroid(&clip, 128.0);
    let (dx, dy) = clip.reading.to_display(cx, cy);
    assert!(
        (dx - 11.5).abs() < 1.5 && (dy - 139.5).abs() < 1.5,
        "block at ({dx}, {dy})"
    );
}

#[test]
fn dropped_and_duplicated_frames_are_counted() {
    let dir = tempfile::tempdir().unwrap();
    let spec = SynthSpec {
        frames: 40,
        ..small_spec()
    };
    let source = write(dir.path(), "source.mp4", &spec);
    let source = source.to_str().unwrap();

    let dropped = dir.path().join("dropped.mp4");
    run_ffmpeg(&[
        "-i",
        source,
        "-vf",
        "select='not(eq(n,10))'",
        "-fps_mode",
        "passthrough",
        "-c:v",
        "libx264",
        "-crf",
        "18",
        dropped.to_str().unwrap(),
    ]);
    let clip = decode_all(&dropped);
    assert_eq!(clip.reading.info.frame_count, 39);
    assert_eq!(clip.reading.info.dropped_frames, 1);
    assert_eq!(clip.reading.info.duplicated_frames, 0);
    assert!((clip.reading.info.measured_fps - 30.0).abs() < 1e-3);
    let gap = clip.frames[10].t_s - clip.frames[9].t_s;
    assert!((gap - 2.0 / 30.0).abs() < 1e-3, "gap {gap}");

    let frozen = dir.path().join("frozen.mp4");
    run_ffmpeg(&[
        "-i",
        source,
        "-filter_complex",
        "[0:v]split[main][copy];[main][copy]freezeframes=first=20:last=20:replace=19[v]",
        "-map",
        "[v]",
        "-c:v",
        "libx264",
        "-crf",
        "18",
        frozen.to_str().unwrap(),
    ]);
    let clip = decode_all(&frozen);
    assert_eq!(clip.reading.info.frame_count, 40);
    assert_eq!(clip.reading.info.duplicated_frames, 1);
    assert_eq!(clip.reading.info.dropped_frames, 0);
    assert_eq!(clip.frames.len(), 40, "duplicates are still returned");
}

#[test]
fn clips_without_timestamps_fall_back_to_the_fps_hint() {
    let dir = tempfile::tempdir().unwrap();
    let source = write(dir.path(), "source.mp4", &small_spec());
    let raw = dir.path().join("raw.h264");
    run_ffmpeg(&[
        "-i",
        source.to_str().unwrap(),
        "-c",
        "copy",
        "-f",
        "h264",
        raw.to_str().unwrap(),
    ]);
    let request = DecodeRequest {
        fps_hint: Some(24.0),
        ..DecodeRequest::default()
    };
    let clip = decode::decode(&raw, &DecodeLimits::default(), &request).unwrap();
    assert_eq!(clip.frames.len(), 30);
    assert!((clip.frames[12].t_s - 0.5).abs() < 1e-9);
    assert_eq!(clip.reading.info.measured_fps, 24.0);
    assert!(
        clip.reading
            .notes
            .iter()
            .any(|note| note.contains("timed by their index")),
        "{:?}",
        clip.reading.notes
    );
}

#[test]
fn other_codecs_and_containers_decode() {
    let dir = tempfile::tempdir().unwrap();
    let source = write(dir.path(), "source.mp4", &small_spec());
    let reference = decode_all(&source);
    // (file, encoder, ffmpeg output options, codec, container)
    let cases = [
        ("h264.mkv", "libx264", "-c copy", "h264", "matroska"),
        (
            "vp9.webm",
            "libvpx-vp9",
            "-c:v libvpx-vp9 -b:v 0 -crf 30 -deadline realtime",
            "vp9",
            "webm",
        ),
        (
            "vp8.webm",
            "libvpx",
            "-c:v libvpx -b:v 2M -deadline realtime",
            "vp8",
            "webm",
        ),
        (
            "hevc.mp4",
            "libx265",
            "-c:v libx265 -preset ultrafast -crf 18 -x265-params log-level=none",
            "hevc",
            "mp4",
        ),
        // Ten-bit HEVC, as HDR phone clips are.
        (
            "hevc10.mov",
            "libx265",
            "-c:v libx265 -preset ultrafast -crf 18 -pix_fmt yuv420p10le -x265-params log-level=none",
            "hevc",
            "mov",
        ),
    ];
    for (name, encoder, options, codec, container) in cases {
        if !has_encoder(encoder) {
            println!("note: ffmpeg lacks the {encoder} encoder; skipping {name}");
            continue;
        }
        let path = dir.path().join(name);
        let mut args = vec!["-i", source.to_str().unwrap()];
        args.extend(options.split_whitespace());
        args.push(path.to_str().unwrap());
        run_ffmpeg(&args);
        let clip = decode_all(&path);
        assert_decodes_like(&clip, &reference, name, (codec, container));
    }
}

/// A re-encoding of the 30-frame, 30 fps source: every frame, timed from zero (Matroska stores
/// milliseconds), none dropped, the codec and container named, the picture as the source's.
fn assert_decodes_like(
    clip: &DecodedClip,
    reference: &DecodedClip,
    name: &str,
    (codec, container): (&str, &str),
) {
    assert_eq!(clip.frames.len(), 30, "{name}");
    let names = (
        clip.reading.info.codec.as_str(),
        clip.reading.info.container.as_str(),
    );
    assert_eq!(names, (codec, container), "{name}");
    for (index, frame) in clip.frames.iter().enumerate() {
        let error = (frame.t_s - index as f64 / 30.0).abs();
        assert!(error < 1.5e-3, "{name} frame {index}: {} s", frame.t_s);
    }
    let fps = clip.reading.info.measured_fps;
    assert!((fps - 30.0).abs() < 0.5, "{name}: {fps} fps");
    assert_eq!(clip.reading.info.dropped_frames, 0, "{name}");
    let difference = mean_abs_gray_diff(clip, reference);
    assert!(
        difference < 4.0,
        "{name}: grey differs from the source by {difference}"
    );
}

fn mean_abs_gray_diff(a: &DecodedClip, b: &DecodedClip) -> f64 {
    let (a, b) = (&a.frames[0].gray, &b.frames[0].gray);
    assert_eq!((a.width, a.height), (b.width, b.height));
    let total: f64 = a
        .data
        .iter()
        .zip(&b.data)
        .map(|(x, y)| (x - y).abs() as f64)
        .sum();
    total / a.data.len() as f64
}

#[test]
fn colour_matrix_and_range_tags_are_honoured() {
    let dir = tempfile::tempdir().unwrap();
    // One orange encoded with the BT.709 and the BT.601 matrix in limited range, and in full
    // range (as JPEG-style encoders write it): each must decode to (192, 64, 32).
    let cases = [
        ("bt709.mp4", "bt709", "bt709", "tv", "yuv420p"),
        ("bt601.mp4", "bt601", "smpte170m", "tv", "yuv420p"),
        ("full.mp4", "bt601", "smpte170m", "pc", "yuvj420p"),
    ];
    for (name, matrix, tag, range, pix_fmt) in cases {
        let path = dir.path().join(name);
        let filter = format!("scale=out_color_matrix={matrix}:out_range={range},format={pix_fmt}");
        let options = format!("-colorspace {tag} -color_range {range} -c:v libx264 -crf 10");
        let mut args = vec!["-f", "lavfi", "-i", "color=c=0xC04020:s=64x64:r=30:d=0.2"];
        args.extend(["-vf", &filter]);
        args.extend(options.split_whitespace());
        args.push(path.to_str().unwrap());
        run_ffmpeg(&args);
        let clip = decode_all(&path);
        let preview = &clip.reading.preview_rgb;
        let at = (32 * preview.width as usize + 32) * 3;
        let rgb = &preview.rgb[at..at + 3];
        for (channel, expected) in rgb.iter().zip([192u8, 64, 32]) {
            assert!(
                channel.abs_diff(expected) <= 4,
                "{name}: decoded {rgb:?}, expected [192, 64, 32]"
            );
        }
        // The planes carry the same colour: Y, B − Y, R − Y.
        let frame = &clip.frames[0];
        let luma = 0.299 * 192.0 + 0.587 * 64.0 + 0.114 * 32.0;
        assert!((frame.gray.get(32, 32) - luma).abs() < 3.0);
        assert!((frame.chroma(0).get(32, 32) - (32.0 - luma)).abs() < 5.0);
        assert!((frame.chroma(1).get(32, 32) - (192.0 - luma)).abs() < 5.0);
    }
}

#[test]
fn limits_are_enforced_before_decoding() {
    let dir = tempfile::tempdir().unwrap();
    let path = write(dir.path(), "limits.mp4", &small_spec());
    let request = DecodeRequest::default();
    let short = DecodeLimits {
        max_duration_s: 0.5,
        ..DecodeLimits::default()
    };
    assert!(matches!(
        decode_err(&path, &short, &request),
        EngineError::TooLong { .. }
    ));
    assert!(matches!(
        decode::probe(&path, &short),
        Err(EngineError::TooLong { .. })
    ));
    let few = DecodeLimits {
        max_frames: 10,
        ..DecodeLimits::default()
    };
    assert!(matches!(
        decode_err(&path, &few, &request),
        EngineError::TooManyFrames { limit: 10 }
    ));
    let small = DecodeLimits {
        max_pixels: 100 * 100,
        ..DecodeLimits::default()
    };
    let error = decode_err(&path, &small, &request);
    assert!(
        matches!(
            error,
            EngineError::TooManyPixels {
                width: 160,
                height: 120,
                ..
            }
        ),
        "{error}"
    );
    // Matroska declares no frame count: packets are counted while demuxing.
    let mkv = dir.path().join("limits.mkv");
    run_ffmpeg(&[
        "-i",
        path.to_str().unwrap(),
        "-c",
        "copy",
        mkv.to_str().unwrap(),
    ]);
    let error = decode_err(&mkv, &few, &request);
    assert!(
        matches!(error, EngineError::TooManyFrames { limit: 10 }),
        "{error}"
    );
    assert!(matches!(
        decode::probe(&mkv, &few),
        Err(EngineError::TooManyFrames { .. })
    ));
    let tiny_side = DecodeRequest {
        max_working_side: 4,
        ..DecodeRequest::default()
    };
    assert_eq!(
        decode_err(&path, &DecodeLimits::default(), &tiny_side).code(),
        "invalid_options"
    );
}

#[test]
fn bad_files_get_stable_error_codes() {
    let dir = tempfile::tempdir().unwrap();
    let limits = DecodeLimits::default();
    let request = DecodeRequest::default();
    let code = |path: &Path| decode_err(path, &limits, &request).code();

    let empty = dir.path().join("empty.mp4");
    std::fs::write(&empty, b"").unwrap();
    assert_eq!(code(&empty), "empty_file");
    assert_eq!(
        decode::probe(&empty, &limits).unwrap_err().code(),
        "empty_file"
    );

    let text = dir.path().join("notes.mp4");
    std::fs::write(
        &text,
        "these are not the frames you are looking for\n".repeat(50),
    )
    .unwrap();
    assert_eq!(code(&text), "not_a_video");

    let missing = dir.path().join("missing.mp4");
    assert_eq!(code(&missing), "io_error");

    let still = dir.path().join("still.png");
    run_ffmpeg(&[
        "-f",
        "lavfi",
        "-i",
        "testsrc2=s=64x48",
        "-frames:v",
        "1",
        still.to_str().unwrap(),
    ]);
    assert_eq!(code(&still), "not_a_video");

    let audio = dir.path().join("tone.m4a");
    run_ffmpeg(&[
        "-f",
        "lavfi",
        "-i",
        "sine=d=1",
        "-c:a",
        "aac",
        audio.to_str().unwrap(),
    ]);
    assert_eq!(code(&audio), "no_video_stream");

    // Truncated uploads. ffmpeg writes the MP4 index (moov) last: half a file has none.
    let spec = SynthSpec {
        frames: 60,
        ..small_spec()
    };
    let whole = write(dir.path(), "whole.mp4", &spec);
    let bytes = std::fs::read(&whole).unwrap();
    let cut = |name: &str, data: &[u8]| {
        let path = dir.path().join(name);
        std::fs::write(&path, data).unwrap();
        path
    };
    let half = cut("half.mp4", &bytes[..bytes.len() / 2]);
    let error = decode_err(&half, &limits, &request);
    assert_eq!(error.code(), "corrupt_video", "{error}");
    let header = cut("header.mp4", &bytes[..64]);
    assert_eq!(code(&header), "corrupt_video");

    // With the index first ("faststart", as phones write), a cut file keeps its index: what
    // remains of the data decodes if it is most of the clip, else the file is corrupt.
    let faststart = dir.path().join("faststart.mp4");
    run_ffmpeg(&[
        "-i",
        whole.to_str().unwrap(),
        "-c",
        "copy",
        "-movflags",
        "+faststart",
        faststart.to_str().unwrap(),
    ]);
    let bytes = std::fs::read(&faststart).unwrap();
    let most = cut("most.mp4", &bytes[..bytes.len() * 85 / 100]);
    let clip = decode_all(&most);
    assert!(
        clip.frames.len() >= 30 && clip.frames.len() < 60,
        "{} frames",
        clip.frames.len()
    );
    assert!(
        clip.reading
            .notes
            .iter()
            .any(|note| note.contains("ends early")),
        "{:?}",
        clip.reading.notes
    );
    let little = cut("little.mp4", &bytes[..bytes.len() * 30 / 100]);
    assert_eq!(code(&little), "corrupt_video");
    let index_only = cut("index_only.mp4", &bytes[..bytes.len().min(4096)]);
    assert_eq!(code(&index_only), "corrupt_video");
}

/// Decoding and conversion run on different threads: a picture that changes size halfway
/// must end in a clear error from the converter, not a decoder left waiting to hand on frames.
#[test]
fn a_picture_that_changes_size_mid_clip_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let part = |name: &str, size: &str, offset_s: &str| {
        let path = dir.path().join(name);
        run_ffmpeg(&[
            "-f",
            "lavfi",
            "-i",
            &format!("testsrc=size={size}:rate=30"),
            "-t",
            "1",
            "-c:v",
            "mpeg2video",
            "-output_ts_offset",
            offset_s,
            path.to_str().unwrap(),
        ]);
        std::fs::read(path).unwrap()
    };
    // MPEG-TS segments join by plain concatenation.
    let joined = dir.path().join("resized.ts");
    let mut bytes = part("first.ts", "160x120", "0");
    bytes.extend(part("second.ts", "128x96", "1"));
    std::fs::write(&joined, bytes).unwrap();
    let error = decode_err(&joined, &DecodeLimits::default(), &DecodeRequest::default());
    assert_eq!(error.code(), "corrupt_video", "{error}");
    assert!(error.to_string().contains("160×120"), "{error}");
}

#[test]
fn bare_decode_counts_every_frame() {
    let dir = tempfile::tempdir().unwrap();
    let path = write(dir.path(), "bare.mp4", &small_spec());
    let stats = decode::bare_decode(&path).unwrap();
    assert_eq!(stats.frames, 30);
    assert_eq!((stats.width, stats.height), (160, 120));
    assert!(stats.seconds > 0.0);
}

/// What browsers' MediaRecorder writes: WebM (VP8 or VP9) with Opus sound and no index or
/// duration (a live stream's layout), Safari's fragmented MP4, and timestamps that start late.
#[test]
fn what_browsers_record_decodes_with_every_frame_timed_from_zero() {
    let dir = tempfile::tempdir().unwrap();
    let source = write(dir.path(), "source.mp4", &small_spec());
    let reference = decode_all(&source);
    let sound = "-f lavfi -t 1 -i sine=frequency=440:sample_rate=48000";
    // (file, encoders needed, ffmpeg output options, codec, container)
    let cases = [
        (
            "recorder-vp8.webm",
            ["libvpx", "libopus"],
            "-map 0:v -map 1:a -c:v libvpx -b:v 2M -deadline realtime -c:a libopus -live 1",
            "vp8",
            "webm",
        ),
        (
            "recorder-vp9.webm",
            ["libvpx-vp9", "libopus"],
            "-map 0:v -map 1:a -c:v libvpx-vp9 -b:v 0 -crf 30 -deadline realtime -c:a libopus \
             -live 1",
            "vp9",
            "webm",
        ),
        (
            "safari-fragmented.mp4",
            ["libx264", "aac"],
            "-map 0:v -map 1:a -c:v libx264 -c:a aac \
             -movflags frag_keyframe+empty_moov+default_base_moof",
            "h264",
            "mp4",
        ),
        (
            "late-start.webm",
            ["libvpx", "libopus"],
            "-map 0:v -map 1:a -c:v libvpx -b:v 2M -deadline realtime -c:a libopus \
             -output_ts_offset 3.25",
            "vp8",
            "webm",
        ),
    ];
    for (name, encoders, options, codec, container) in cases {
        if let Some(missing) = encoders.iter().find(|e| !has_encoder(e)) {
            println!("note: ffmpeg lacks the {missing} encoder; skipping {name}");
            continue;
        }
        let path = dir.path().join(name);
        let mut args = vec!["-i", source.to_str().unwrap()];
        args.extend(sound.split_whitespace());
        args.extend(options.split_whitespace());
        args.push(path.to_str().unwrap());
        run_ffmpeg(&args);
        let clip = decode_all(&path);
        assert_decodes_like(&clip, &reference, name, (codec, container));
    }
}
