#!/usr/bin/env python3
"""Independent cross-check of a clip's speed, for clips filmed along the rotation axis (0°).

Matches ORB features between consecutive frames (OpenCV), fits a similarity transform to the
moving matches with RANSAC and reports the median rotation per frame over frames 3..33 (the
thesis's window) as RPM, using the frames' own timestamps. It shares no code or assumption
with spinrate's pipeline, so agreement between the two says the label, not the method, is off.
Under a tilted view the image-plane rotation is not the object's; use it at 0° only.

    pip install opencv-python-headless numpy
    tools/orb_crosscheck.py ../shared/dgbp/videos/video0_22.mp4
"""
import math
import sys

import cv2
import numpy as np


def main(path: str, first: int = 3, last: int = 33) -> None:
    capture = cv2.VideoCapture(path)
    frames, times = [], []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        times.append(capture.get(cv2.CAP_PROP_POS_MSEC) / 1000.0)
        frames.append(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY))
    orb = cv2.ORB_create(3000)
    features = [orb.detectAndCompute(f, None) for f in frames]
    matcher = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
    steps = []
    for i in range(first, last):
        (k1, d1), (k2, d2) = features[i], features[i + 1]
        matches = matcher.match(d1, d2)
        p1 = np.float32([k1[m.queryIdx].pt for m in matches])
        p2 = np.float32([k2[m.trainIdx].pt for m in matches])
        moving = np.linalg.norm(p1 - p2, axis=1) > 1.5  # the background stays put
        if moving.sum() < 8:
            continue
        transform, _ = cv2.estimateAffinePartial2D(p1[moving], p2[moving], ransacReprojThreshold=2.0)
        if transform is not None:
            steps.append(math.degrees(math.atan2(transform[1, 0], transform[0, 0])))
    interval = (times[last] - times[first]) / (last - first)
    step = float(np.median(steps))
    print(f"{path}: {step:.2f}°/frame, {abs(step) / interval / 6.0:.2f} RPM ({len(steps)} frame pairs)")


if __name__ == "__main__":
    main(sys.argv[1])
