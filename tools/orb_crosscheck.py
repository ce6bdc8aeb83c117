#!/usr/bin/env python3
"""Independent cross-check of a clip's speed, at any view angle.

Matches ORB features between consecutive frames (OpenCV) and fits a homography to the moving
matches with RANSAC. Points on a plane turning about its normal move by a homography that is
conjugate to a rotation, so the angle of its complex eigenvalues (relative to the real one) is
the turn per frame whatever the view. Reports the median turn per frame over frames 3..33 (the
thesis's window) as RPM, timed by the frames' own timestamps. It shares no code with
spinrate's pipeline, so agreement between the two says the label, not the method, is off.
ORB needs texture that survives a frame's turn: above ~60°/frame, and on the bare spinner
(little texture but the bearing), it finds too few matches and says so.

    pip install opencv-python-headless numpy
    tools/orb_crosscheck.py ../shared/dgbp/videos/video0_22.mp4
"""
import math
import sys

import cv2
import numpy as np

import clip_frames


def turn_degrees(homography: np.ndarray):
    """Turn of a homography conjugate to a rotation, or None when it is not one."""
    eigenvalues = np.linalg.eigvals(homography)
    order = np.argsort(np.abs(eigenvalues.imag))
    real, pair = eigenvalues[order[0]], eigenvalues[order[2]]
    if abs(real.real) < 1e-12:
        return None
    ratio = pair / real.real
    if abs(abs(ratio) - 1.0) > 0.05:  # a rotation keeps lengths on its plane
        return None
    return math.degrees(abs(math.atan2(ratio.imag, ratio.real)))


def main(path: str, first: int = 3, last: int = 33) -> None:
    frames, times = clip_frames.read_frames(path, lambda f: cv2.cvtColor(f, cv2.COLOR_BGR2GRAY))
    orb = cv2.ORB_create(4000)
    features = [orb.detectAndCompute(f, None) for f in frames]
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
    steps = []
    for i in range(first, last):
        (k1, d1), (k2, d2) = features[i], features[i + 1]
        if d1 is None or d2 is None:
            continue
        matches = matcher.match(d1, d2)
        p1 = np.float32([k1[m.queryIdx].pt for m in matches])
        p2 = np.float32([k2[m.trainIdx].pt for m in matches])
        moving = np.linalg.norm(p1 - p2, axis=1) > 1.5  # the background stays put
        if moving.sum() < 12:
            continue
        homography, _ = cv2.findHomography(p1[moving], p2[moving], cv2.RANSAC, 2.0)
        if homography is None:
            continue
        turn = turn_degrees(homography)
        if turn is not None and turn > 0.05:
            steps.append(turn)
    if len(steps) < (last - first) // 2:
        print(f"{path}: too few frame pairs with a measurable turn ({len(steps)})")
        return
    interval = (times[last] - times[first]) / (last - first)
    step = float(np.median(steps))
    print(f"{path}: {step:.2f}°/frame, {step / interval / 6.0:.2f} RPM ({len(steps)} frame pairs)")


if __name__ == "__main__":
    main(sys.argv[1])
