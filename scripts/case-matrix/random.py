"""Random probes: clips of the case matrix's classes with parameters drawn at random, made with
`spinrate synth` and measured with the case matrix's report. The fixed matrix is what the
engine has been tuned on; random draws find what it does not hold (a slow-motion spin-down
read fast, a marked spinner past its limit answered as an arm's copy were found this way).

    python3 scripts/case-matrix/random.py SEED COUNT DIR [SPINRATE_BINARY]

Writes DIR/specs.txt (one `name|synth options` line per clip, as specs.txt), makes the clips
not already in DIR two at a time, then prints the report.
"""
import math
import os
import random
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor


def draw(rng):
    """One clip's `spinrate synth` options."""
    kind = rng.choice(["texture", "texture", "symmetric", "markers", "fan", "fan", "fan", "spokes"])
    fps = rng.choice([24, 30, 30, 30, 60, 60, 120, 240])
    # Phones film a few seconds; slow motion is kept to 1.5 s, which is hundreds of frames.
    seconds = rng.choice([2.0, 2.5, 3.0])
    frames = int(fps * seconds) if fps <= 60 else int(fps * 1.5)
    rpm = round(math.exp(rng.uniform(math.log(8), math.log(3000))), 1)
    if rng.random() < 0.3:
        rpm = -rpm
    size = rng.choice(["640x480", "640x480", "1280x720", "480x640"])
    options = [f"--rpm {rpm} --fps {fps} --frames {frames} --size {size}"]
    if kind == "texture":
        pattern = "texture"
    elif kind in ("symmetric", "markers"):
        pattern = f"{kind}:{rng.choice([2, 3, 4, 5])}"
    elif kind == "fan":
        pattern = f"fan:{rng.choice([2, 3, 3, 4, 5, 6])}"
        pattern += "".join(f":{m}" for m in ["thin", "translucent", "marked"] if rng.random() < 0.25)
        if rng.random() < 0.25:
            options.append("--housing")
        elif rng.random() < 0.15:
            options.append(f"--grille {rng.choice(['bars:6', 'rings:3', 'bars:10'])}")
    else:
        pattern = f"spokes:{rng.choice([3, 5, 6, 8, 12, 16])}"
        if rng.random() < 0.3:
            pattern += ":valve"
    if rng.random() < 0.5:
        options.append(f"--tilt {rng.randint(5, 60)} --tilt-axis {rng.randint(0, 180)}")
    if rng.random() < 0.3:
        options.append(f"--radius {rng.uniform(0.5, 0.95):.2f}")
    blur = rng.choice([0, 0, 0.1, 0.25, 0.5, 0.5, 0.8])
    if blur:
        options.append(f"--blur {blur}")
    if rng.random() < 0.35:
        # A sensor reads its rows out within a frame interval (slow motion reads fast).
        readout_ms = min(rng.choice([8, 12, 18, 25, 33]), math.floor(10000 / fps) / 10)
        options.append(f"--rolling-shutter-ms {readout_ms:g}")
    if rng.random() < 0.4:
        options.append(f"--noise {rng.choice([1, 2, 4])}")
    if rng.random() < 0.2:
        options.append(f"--shake {rng.choice([1, 2, 3])}")
    if rng.random() < 0.2:
        options.append(f"--rpm-change {-round(rpm * rng.uniform(0.05, 0.3), 1)}")
    options.append(f"--seed {rng.randint(1, 999)}")
    return f"--pattern {pattern} " + " ".join(options)


def main():
    seed, count, directory = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    binary = sys.argv[4] if len(sys.argv) > 4 else os.path.join(root, "target/release/spinrate")
    os.makedirs(directory, exist_ok=True)
    rng = random.Random(seed)
    specs = [(f"r{seed}_{i:02d}", draw(rng)) for i in range(count)]
    with open(os.path.join(directory, "specs.txt"), "w") as out:
        out.writelines(f"{name}|{options}\n" for name, options in specs)

    def make(spec):
        name, options = spec
        clip = os.path.join(directory, name + ".mp4")
        if os.path.exists(clip):
            return
        with open(os.path.join(directory, name + ".truth.json"), "w") as truth:
            subprocess.run([binary, "synth", clip, *options.split()], stdout=truth, check=True)

    with ThreadPoolExecutor(max_workers=2) as pool:
        list(pool.map(make, specs))
    report = os.path.join(root, "scripts/case-matrix/report.py")
    subprocess.run([sys.executable, report, binary, directory], check=True)


if __name__ == "__main__":
    main()
