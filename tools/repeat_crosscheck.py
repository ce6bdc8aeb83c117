#!/usr/bin/env python3
"""Independent, geometry-free check of a claimed speed: where does the picture repeat?

A turning object looks the same again after one turn, whatever the view angle, the centre,
perspective or the tracker. Given a claimed speed (a label, or spinrate's answer), this looks
for each start frame in the window (default 0.1-1.1 s, the thesis's frames 3..33) for the
lag within +-25 % of the claimed turn at which the picture of the moving pixels comes back
closest (the minimum of the mean squared difference, refined by a parabola), times it by
the frames' own timestamps, and reports the median as RPM. A claim that differs from it by
more than the sub-frame resolution is contradicted by the video itself. It shares no code
with spinrate (OpenCV decoding and arithmetic only). It needs the picture to repeat within
the clip: at least one turn after each start. Each repeat spans a whole turn after its
start, so on an object that slows down it measures about half a turn later than the window.

    pip install opencv-python-headless numpy
    tools/repeat_crosscheck.py ../shared/dgbp/videos/video0_74.mp4 --rpm 126.76
"""
import argparse
import statistics

import cv2
import numpy as np

import clip_frames


def read_frames(path):
    """Half-size colour frames as float32 and their timestamps in seconds."""
    frames, times = clip_frames.read_frames(
        path, lambda f: cv2.resize(f, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA))
    return np.asarray(frames, dtype=np.float32), np.asarray(times)


def repeat_lag(frames, mask, start, expected_lag):
    """Sub-frame lag of the closest repeat within +-25 % of `expected_lag`, or None."""
    reference = frames[start][mask]
    low = max(1, int(expected_lag * 0.75))
    high = int(expected_lag * 1.25) + 2
    if start + high >= len(frames):
        return None
    lags = list(range(low, high))
    curve = [np.mean((frames[start + lag][mask] - reference) ** 2) for lag in lags]
    i = int(np.argmin(curve))
    if i == 0 or i == len(curve) - 1:
        return None  # no minimum inside the range: the picture does not repeat there
    left, value, right = curve[i - 1], curve[i], curve[i + 1]
    denominator = left - 2 * value + right
    offset = 0.5 * (left - right) / denominator if denominator > 0 else 0.0
    return lags[i] + offset


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("clip")
    parser.add_argument("--rpm", type=float, required=True, help="the claimed speed")
    parser.add_argument("--window", default="0.1:1.1", help="START:END seconds of the starts")
    args = parser.parse_args()
    start_s, end_s = (float(v) for v in args.window.split(":"))
    frames, times = read_frames(args.clip)
    if len(frames) < 6:
        raise SystemExit(f"{args.clip}: too few frames")
    # The moving pixels: the picture's temporal spread, top 30 %.
    spread = frames.std(axis=0).mean(axis=2)
    mask = spread > np.percentile(spread, 70)
    starts = [i for i, t in enumerate(times) if start_s <= t <= end_s]
    frame_s = float(np.median(np.diff(times)))
    expected_lag = 60.0 / args.rpm / frame_s
    periods = []
    for start in starts:
        lag = repeat_lag(frames, mask, start, expected_lag)
        if lag is None:
            continue
        index = np.arange(len(times))
        periods.append(float(np.interp(start + lag, index, times)) - times[start])
    name = args.clip.rsplit("/", 1)[-1]
    if len(periods) < 3:
        raise SystemExit(f"{name}: the picture does not repeat near {expected_lag:.1f} frames "
                         "within the clip")
    period = statistics.median(periods)
    measured = 60.0 / period
    print(f"{name}: claimed {args.rpm:.2f} RPM (a turn in {expected_lag:.2f} frames); the "
          f"picture repeats every {period / frame_s:.2f} frames ({len(periods)} starts): "
          f"{measured:.2f} RPM, {100.0 * (args.rpm - measured) / measured:+.1f} % claimed")


if __name__ == "__main__":
    main()
