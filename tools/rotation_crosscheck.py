#!/usr/bin/env python3
"""Independent check of a face-on clip's speed: rotate one frame onto another by brute force.

Seen along its axis (view angle near 0 deg), a turning object's picture turns rigidly about the
axis image. This takes the change from the frame at START seconds to the next one (a
difference picture: whatever does not move, such as the background, cancels), rotates it
about the given centre (in the clip's own pixels) in steps of 0.25 deg over the whole turn,
keeps the angle at which it best matches the change from the frame at END seconds to the next
inside the given radius (least mean squared difference), and reports it as RPM over the
frames' own timestamps. It needs the object to turn less
than half a turn between the frames, or a symmetric object can match a copy; it shares no
code with spinrate (OpenCV only). The centre and radius are easy to read off spinrate's
diagnostics (`rotation_centre`, `object_ellipse`) or from a frame.

    pip install opencv-python-headless numpy
    tools/rotation_crosscheck.py ../shared/dgbp/videos/video0_26.mp4 --centre 428,435 \\
        --radius 312 [--window 0.1:1.1]
"""
import argparse

import cv2
import numpy as np

import clip_frames

# Matching at about this many pixels across is plenty and keeps the 1440 trials quick.
WORKING_SIDE = 320


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("clip")
    parser.add_argument("--centre", required=True, help="X,Y of the axis image, clip pixels")
    parser.add_argument("--radius", type=float, required=True, help="object radius, clip pixels")
    parser.add_argument("--window", default="0.1:1.1", help="START:END seconds")
    args = parser.parse_args()
    start_s, end_s = (float(v) for v in args.window.split(":"))
    frames, times = clip_frames.read_frames(
        args.clip, lambda f: cv2.cvtColor(f, cv2.COLOR_BGR2GRAY))
    if len(frames) < 2:
        raise SystemExit(f"{args.clip}: too few frames")
    first = int(np.argmin([abs(t - start_s) for t in times]))
    last = int(np.argmin([abs(t - end_s) for t in times]))
    if last <= first or last + 1 >= len(frames):
        raise SystemExit(f"{args.clip}: the window holds fewer than two frames")
    scale = min(1.0, WORKING_SIDE / max(frames[0].shape))
    shrink = lambda f: cv2.resize(f, None, fx=scale, fy=scale,
                                  interpolation=cv2.INTER_AREA).astype(np.float32)
    a = shrink(frames[first + 1]) - shrink(frames[first])
    b = shrink(frames[last + 1]) - shrink(frames[last])
    cx, cy = (float(v) * scale for v in args.centre.split(","))
    radius = args.radius * scale
    ys, xs = np.mgrid[0:a.shape[0], 0:a.shape[1]]
    inside = (xs - cx) ** 2 + (ys - cy) ** 2 < radius ** 2
    mismatch = []
    for degrees in np.arange(-180.0, 180.0, 0.25):
        turn = cv2.getRotationMatrix2D((cx, cy), degrees, 1.0)
        turned = cv2.warpAffine(a, turn, (a.shape[1], a.shape[0]), flags=cv2.INTER_LINEAR)
        mismatch.append((float(np.mean((turned - b)[inside] ** 2)), degrees))
    _, degrees = min(mismatch)
    # Each difference stands for the midpoint of its two frames.
    seconds = 0.5 * (times[last] + times[last + 1] - times[first] - times[first + 1])
    name = args.clip.rsplit("/", 1)[-1]
    print(f"{name}: the changes after {times[first]:.3f} s and after {times[last]:.3f} s differ "
          f"by a turn of {abs(degrees):.2f} deg in {seconds:.3f} s: "
          f"{abs(degrees) / seconds / 6.0:.2f} RPM")


if __name__ == "__main__":
    main()
