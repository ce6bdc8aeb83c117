"""Frames of a clip with their own timestamps (OpenCV), shared by the cross-check tools."""
import cv2


def read_frames(path, convert):
    """`convert(frame)` of every decoded BGR frame, and each frame's time in seconds."""
    capture = cv2.VideoCapture(path)
    frames, times = [], []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        times.append(capture.get(cv2.CAP_PROP_POS_MSEC) / 1000.0)
        frames.append(convert(frame))
    return frames, times
