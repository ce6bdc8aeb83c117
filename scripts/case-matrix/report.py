"""Measures every clip of the case matrix and prints one line per clip (see run.sh)."""
import glob
import json
import os
import subprocess
import sys

binary, clips, options = sys.argv[1], sys.argv[2], sys.argv[3:]
wrong = 0
for clip in sorted(glob.glob(os.path.join(clips, "*.mp4"))):
    name = os.path.basename(clip)[:-4]
    truth = json.load(open(os.path.join(clips, name + ".truth.json")))
    run = subprocess.run([binary, "estimate", clip, "--json", *options],
                         capture_output=True, text=True)
    try:
        m = json.loads(run.stdout)
    except json.JSONDecodeError:
        print(f"{name:16} ERROR {run.stderr.strip()[-200:]}")
        continue
    window = m["diagnostics"].get("window") or {"start_s": 0.0, "end_s": truth["last_frame_s"]}
    middle = 0.5 * (window["start_s"] + min(window["end_s"], truth["last_frame_s"]))
    # The speed changes linearly, so the mean over the window is the speed at its middle.
    true_rpm = abs(truth["rpm_start"] + truth["rpm_change_per_s"] * middle)
    rpm = m.get("rpm") or 0.0
    error = 100.0 * (rpm - true_rpm) / true_rpm
    candidates = [c["rpm"] for c in m.get("candidates", [])]
    rank = next((i for i, c in enumerate(candidates) if abs(c - true_rpm) <= 0.01 * true_rpm), None)
    if m["status"] == "ok":
        verdict = "WRONG-OK" if abs(error) > 2.0 else "ok"
    elif m["status"] == "ambiguous":
        verdict = "ambiguous" if rank is not None else "AMBIGUOUS-WITHOUT-TRUTH"
    else:
        verdict = "FAILED"
    wrong += verdict == "WRONG-OK"
    smear = m["diagnostics"].get("edge_smear_deg")
    smear = "-" if smear is None else f"{smear:.1f}"
    shown = ", ".join(f"{c:.1f}" for c in candidates[:4])
    print(f"{name:16} truth {true_rpm:7.1f} {m['status']:9} {rpm:8.1f} {error:+8.2f} % "
          f"rank {rank} smear {smear:>5} {verdict:10} [{shown}]")
print(f"wrong ok answers: {wrong}")
