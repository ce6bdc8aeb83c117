// spinrate capture page: film with the phone's rear camera, upload, read the answer. Plain
// JavaScript, no build step. The camera is set up the way /v1/capture-profile recommends for
// the expected speed, as far as the browser lets a page set it; the page says what it could
// not apply.
"use strict";

const POLL_MS = 1000;
const DEFAULT_RECORD_S = 4;
const MAX_RECORD_S = 15;
// The Image Capture spec gives exposureTime in units of 100 µs.
const EXPOSURE_UNIT_NS = 100000;
// Camera2's REQUEST_AVAILABLE_CAPABILITIES values the profile understands.
const BACKWARD_COMPATIBLE = 0;
const MANUAL_SENSOR = 1;
const RECORDER_TYPES = [
  "video/webm;codecs=vp9", "video/webm;codecs=vp8", "video/webm",
  "video/mp4;codecs=avc1", "video/mp4",
];

const FLAG_TEXT = {
  too_few_reliable_points: "few points could be followed",
  low_texture: "the object has little texture to follow",
  camera_motion: "the camera moved",
  dropped_frames: "the phone dropped frames",
  duplicated_frames: "the phone repeated frames",
  view_too_oblique: "the object was filmed too much from the side",
  symmetric_object: "the object looks the same after part of a turn",
  aliased: "it may turn too fast for this frame rate",
  methods_disagree: "the methods disagree",
  no_rotation: "no rotation was seen",
  too_few_frames: "the clip is too short",
  speed_changing: "the speed changed during the clip",
  hint_excludes_all: "no candidate lies in the expected range",
};

const state = {
  stream: null,
  track: null,
  profile: null,
  clip: null,
  uploadKey: null,
  jobId: null,
  pollTimer: null,
};

const $ = (id) => document.getElementById(id);

// ------------------------------------------------------------------ pure parts (unit-tested)

/** The /v1/capture-profile request for this camera, as the browser describes it. */
function captureRequest(capabilities, settings, hints, objectFraction) {
  const caps = capabilities || {};
  const fpsMax = Math.floor((caps.frameRate && caps.frameRate.max) || settings.frameRate || 30);
  const fpsMin = Math.max(1, Math.min(fpsMax, Math.floor((caps.frameRate && caps.frameRate.min) || fpsMax)));
  const manualExposure = Array.isArray(caps.exposureMode) && caps.exposureMode.includes("manual")
    && caps.exposureTime && caps.exposureTime.max > 0;
  const camera = {
    control_ae_available_target_fps_ranges: fpsMin === fpsMax ? [[fpsMax, fpsMax]] : [[fpsMin, fpsMax], [fpsMax, fpsMax]],
    request_available_capabilities: manualExposure ? [BACKWARD_COMPATIBLE, MANUAL_SENSOR] : [BACKWARD_COMPATIBLE],
  };
  if (manualExposure) {
    camera.sensor_info_exposure_time_range = [
      Math.max(1, Math.round(caps.exposureTime.min * EXPOSURE_UNIT_NS)),
      Math.round(caps.exposureTime.max * EXPOSURE_UNIT_NS),
    ];
    if (caps.iso && caps.iso.max > 0) {
      camera.sensor_info_sensitivity_range = [Math.max(1, Math.round(caps.iso.min)), Math.round(caps.iso.max)];
    }
  }
  const request = {
    expected_rpm: { min: hints.rpmMin, max: hints.rpmMax },
    object: { diameter_fraction: Math.min(1, Math.max(0.05, objectFraction)) },
    camera,
  };
  if (settings.width && settings.height) request.video_size = { width: settings.width, height: settings.height };
  if (hints.blades) request.blade_count = hints.blades;
  return request;
}

/**
 * The constraints that apply the profile on this camera, and the recommendations it cannot
 * take (in words, for the screen).
 */
function constraintsFromProfile(profile, capabilities) {
  const caps = capabilities || {};
  const advanced = {};
  const notApplied = [];
  const fpsMax = caps.frameRate && caps.frameRate.max;
  if (fpsMax && fpsMax + 0.5 < profile.fps) {
    notApplied.push(`${profile.fps} fps (this camera offers at most ${Math.floor(fpsMax)} fps here)`);
  }
  const frameRate = fpsMax ? Math.min(profile.fps, fpsMax) : profile.fps;
  if (profile.manual_exposure && profile.exposure_ns) {
    const canExpose = Array.isArray(caps.exposureMode) && caps.exposureMode.includes("manual") && caps.exposureTime;
    if (canExpose) {
      advanced.exposureMode = "manual";
      advanced.exposureTime = Math.max(caps.exposureTime.min, profile.exposure_ns / EXPOSURE_UNIT_NS);
      if (profile.iso && caps.iso) advanced.iso = Math.min(caps.iso.max, Math.max(caps.iso.min, profile.iso));
    } else {
      notApplied.push(`a short exposure of ${profile.shutter || `${profile.exposure_ns} ns`} (this browser cannot set the exposure; good light helps)`);
    }
  }
  if (profile.focus_mode === "auto_once_then_locked") {
    const modes = Array.isArray(caps.focusMode) ? caps.focusMode : [];
    if (modes.includes("single-shot")) advanced.focusMode = "single-shot";
    else if (modes.includes("manual")) advanced.focusMode = "manual";
    else notApplied.push("locked focus (this browser cannot lock it; keep the distance steady)");
  }
  if (profile.mark_one_arm) notApplied.push("mark one blade with a sticker: identical blades limit the speed that can be told apart");
  const constraints = { frameRate: { ideal: frameRate } };
  if (Object.keys(advanced).length) constraints.advanced = [advanced];
  return { constraints, notApplied };
}

/** Seconds to record: what the profile asks for, within reason. */
function recordSeconds(profile) {
  const wanted = profile && profile.clip ? profile.clip.min_duration_s + 0.5 : DEFAULT_RECORD_S;
  return Math.min(MAX_RECORD_S, Math.max(3, wanted));
}

/** The upload's metadata from what the camera actually ran at and the user's hints. */
function metadataFromSettings(settings, hints) {
  const meta = { expected_rpm: { min: hints.rpmMin, max: hints.rpmMax } };
  if (Number.isFinite(settings.frameRate) && settings.frameRate > 0) meta.fps = settings.frameRate;
  if (settings.exposureMode === "manual" && Number.isFinite(settings.exposureTime) && settings.exposureTime > 0) {
    meta.exposure_ns = Math.round(settings.exposureTime * EXPOSURE_UNIT_NS);
  }
  if (Number.isFinite(settings.iso) && settings.iso >= 1) meta.iso = settings.iso;
  if (hints.blades) meta.blade_count = hints.blades;
  const device = (settings.deviceLabel || "").trim();
  meta.device = (device ? `${device} (browser)` : "browser capture").slice(0, 200);
  return meta;
}

function chooseRecorderType() {
  if (typeof MediaRecorder === "undefined") return null;
  return RECORDER_TYPES.find((type) => MediaRecorder.isTypeSupported(type)) || "";
}

function readHints() {
  const number = (id) => {
    const value = parseFloat($(id).value);
    return Number.isFinite(value) ? value : null;
  };
  const rpmMin = number("rpm-min");
  const rpmMax = number("rpm-max");
  const blades = number("blades");
  if (rpmMin === null || rpmMax === null || rpmMin < 0 || rpmMax <= rpmMin) {
    throw new Error("Give the slowest and fastest speed you expect, the fastest above the slowest.");
  }
  if (blades !== null && !(Number.isInteger(blades) && blades >= 1 && blades <= 360)) {
    throw new Error("The number of blades is a whole number from 1 to 360.");
  }
  return { rpmMin, rpmMax, blades };
}

// ------------------------------------------------------------------ talking to the service

// apiKey(), withKey() and storeApiKey() come from /dashboard/api-key.js, shared with the
// dashboard.

async function api(path, options = {}) {
  const response = await fetch(path, { ...options, headers: withKey(options.headers) });
  if (response.status === 401) {
    $("key-row").hidden = false;
    throw new Error("This service needs an API key: enter it above and try again.");
  }
  return response;
}

async function errorText(response) {
  try {
    const body = await response.json();
    if (body && body.error) return body.error.message;
  } catch (_) { /* not JSON */ }
  return `the service answered ${response.status}`;
}

function notice(text) {
  $("notice").textContent = text;
  $("notice").hidden = !text;
}

function show(step) {
  document.body.dataset.step = step;
  for (const id of ["setup", "camera", "sending", "result"]) $(id).hidden = id !== step;
}

// ------------------------------------------------------------------ steps

async function startCamera(event) {
  event.preventDefault();
  notice("");
  let hints;
  try { hints = readHints(); } catch (error) { notice(error.message); return; }
  const key = $("api-key").value.trim();
  if (key) storeApiKey(key);
  if (!window.isSecureContext || !navigator.mediaDevices || !navigator.mediaDevices.getUserMedia) {
    notice("The camera needs a secure page: open this over HTTPS (or on localhost).");
    return;
  }
  try {
    state.stream = await openCamera();
  } catch (error) {
    notice(`The camera could not be opened: ${error.message}`);
    return;
  }
  state.track = state.stream.getVideoTracks()[0];
  state.hints = hints;
  $("preview").srcObject = state.stream;
  show("camera");
  await applyProfile(hints);
}

/** The rear camera at the highest frame rate offered, or any camera if that is refused. */
async function openCamera() {
  const wanted = {
    audio: false,
    video: { facingMode: { ideal: "environment" }, frameRate: { ideal: 60 }, width: { ideal: 1280 }, height: { ideal: 720 } },
  };
  try {
    return await navigator.mediaDevices.getUserMedia(wanted);
  } catch (error) {
    if (error.name !== "OverconstrainedError" && error.name !== "NotReadableError") throw error;
    return navigator.mediaDevices.getUserMedia({ audio: false, video: true });
  }
}

function objectFraction() {
  const guide = document.querySelector(".guide").getBoundingClientRect();
  const view = $("preview").getBoundingClientRect();
  const shorter = Math.min(view.width, view.height) || 1;
  return guide.width / shorter;
}

async function applyProfile(hints) {
  const track = state.track;
  const capabilities = track.getCapabilities ? track.getCapabilities() : {};
  const settings = { ...track.getSettings(), deviceLabel: track.label };
  const lines = [];
  try {
    const response = await api("/v1/capture-profile", {
      method: "POST",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify(captureRequest(capabilities, settings, hints, objectFraction())),
    });
    const body = await response.json();
    if (!response.ok) {
      const reasons = (body.error && body.error.reasons) || [];
      lines.push(...(reasons.length ? reasons.map((r) => r.message) : [body.error ? body.error.message : "no advice"]));
      state.profile = null;
    } else {
      state.profile = body;
      const { constraints, notApplied } = constraintsFromProfile(body, capabilities);
      try {
        await track.applyConstraints(constraints);
      } catch (error) {
        notApplied.push(`the recommended settings (${error.message})`);
      }
      lines.push(...notApplied);
      for (const warning of body.warnings || []) lines.push(warning.message);
    }
  } catch (error) {
    lines.push(`No camera advice: ${error.message}`);
  }
  // More light lets auto-exposure choose a shorter exposure, so less blur: offer the torch.
  $("torch").hidden = !capabilities.torch;
  const now = track.getSettings();
  $("settings").textContent = `Camera: ${now.width || "?"}×${now.height || "?"} at ${now.frameRate ? now.frameRate.toFixed(0) : "?"} fps; each recording lasts ${recordSeconds(state.profile).toFixed(1)} s.`;
  $("not-applied").replaceChildren(...lines.map((text) => {
    const item = document.createElement("li");
    item.textContent = text;
    return item;
  }));
}

async function toggleTorch() {
  const on = $("torch").getAttribute("aria-pressed") !== "true";
  try {
    await state.track.applyConstraints({ advanced: [{ torch: on }] });
    $("torch").setAttribute("aria-pressed", String(on));
    $("torch").textContent = on ? "Turn the light off" : "Turn the light on";
  } catch (error) {
    notice(`The light could not be switched: ${error.message}`);
  }
}

function record() {
  const type = chooseRecorderType();
  if (type === null) { notice("This browser cannot record video (no MediaRecorder)."); return; }
  const recorder = new MediaRecorder(state.stream, type ? { mimeType: type, videoBitsPerSecond: 8000000 } : {});
  const chunks = [];
  recorder.ondataavailable = (event) => { if (event.data.size) chunks.push(event.data); };
  recorder.onstop = () => {
    const mime = recorder.mimeType || type || "video/webm";
    state.clip = new Blob(chunks, { type: mime });
    state.clipName = mime.includes("mp4") ? "capture.mp4" : "capture.webm";
    state.settings = { ...state.track.getSettings(), deviceLabel: state.track.label };
    state.uploadKey = randomKey();
    upload();
  };
  const seconds = recordSeconds(state.profile);
  const started = performance.now();
  $("record").disabled = true;
  $("countdown").hidden = false;
  const tick = setInterval(() => {
    const left = Math.max(0, seconds - (performance.now() - started) / 1000);
    $("countdown").textContent = `Recording… ${left.toFixed(1)} s`;
  }, 100);
  recorder.start(250);
  setTimeout(() => {
    clearInterval(tick);
    $("countdown").hidden = true;
    $("record").disabled = false;
    recorder.stop();
  }, seconds * 1000);
}

function randomKey() {
  const bytes = new Uint8Array(16);
  crypto.getRandomValues(bytes);
  return `capture-${Array.from(bytes, (b) => b.toString(16).padStart(2, "0")).join("")}`;
}

/** Sends the recorded clip; a retry sends the same Idempotency-Key, so it cannot make two jobs. */
function upload() {
  show("sending");
  $("retry").hidden = true;
  const form = new FormData();
  form.append("video", state.clip, state.clipName);
  form.append("metadata", new Blob([JSON.stringify(metadataFromSettings(state.settings, state.hints))], { type: "application/json" }));
  const xhr = new XMLHttpRequest();
  xhr.open("POST", "/v1/jobs");
  xhr.setRequestHeader("Idempotency-Key", state.uploadKey);
  if (apiKey()) xhr.setRequestHeader("Authorization", `Bearer ${apiKey()}`);
  xhr.responseType = "json";
  xhr.upload.addEventListener("progress", (e) => {
    if (e.lengthComputable) $("upload-progress").value = e.loaded / e.total;
  });
  xhr.addEventListener("load", () => {
    const body = xhr.response;
    if (xhr.status === 202 && body && body.id) {
      $("upload-status").textContent = "Sent; measuring…";
      state.jobId = body.id;
      poll();
      return;
    }
    const message = body && body.error ? body.error.message : `the service answered ${xhr.status}`;
    $("upload-status").textContent = `Not accepted: ${message}`;
    if (xhr.status === 401) { $("key-row").hidden = false; show("setup"); }
    // Busy or unreachable: the same clip may be sent again.
    $("retry").hidden = !(xhr.status === 0 || xhr.status === 429 || xhr.status >= 500);
  });
  xhr.addEventListener("error", () => {
    $("upload-status").textContent = "The clip did not reach the service. Check the connection and try again.";
    $("retry").hidden = false;
  });
  $("upload-progress").value = 0;
  $("upload-status").textContent = `Sending ${(state.clip.size / 1e6).toFixed(1)} MB…`;
  xhr.send(form);
}

async function poll() {
  clearTimeout(state.pollTimer);
  try {
    const response = await api(`/v1/jobs/${encodeURIComponent(state.jobId)}`, { cache: "no-store" });
    if (!response.ok) throw new Error(await errorText(response));
    const job = await response.json();
    if (["succeeded", "failed", "canceled"].includes(job.status)) {
      showResult(job);
      return;
    }
    $("upload-status").textContent = `Measuring… ${Math.round((job.progress || 0) * 100)} %`;
  } catch (error) {
    $("upload-status").textContent = `Waiting for the result (${error.message})`;
  }
  state.pollTimer = setTimeout(poll, POLL_MS);
}

function showResult(job) {
  show("result");
  const result = job.result;
  $("job-status").textContent = job.status === "succeeded" ? `Status: ${result.status}` : `The measurement ${job.status}: ${job.error ? job.error.message : ""}`;
  $("rpm").textContent = result && Number.isFinite(result.rpm) ? result.rpm.toFixed(result.rpm >= 100 ? 1 : 2) : "";
  $("rpm").dataset.uncertainty = result && result.rpm_uncertainty != null ? result.rpm_uncertainty : "";
  if (result && result.rpm_uncertainty != null) {
    $("rpm").insertAdjacentText("beforeend", ` ± ${result.rpm_uncertainty.toFixed(result.rpm_uncertainty >= 1 ? 1 : 2)} RPM`);
  }
  const candidates = (result && result.status === "ambiguous" && result.candidates) || [];
  $("candidates").replaceChildren(...(candidates.length ? [
    Object.assign(document.createElement("p"), { textContent: "It could also be one of these speeds (RPM):" }),
    Object.assign(document.createElement("p"), { textContent: candidates.map((c) => c.rpm.toFixed(1)).join(", ") }),
  ] : []));
  const words = [
    ...(job.warnings || []).map((w) => w.message),
    ...((result && result.flags) || []).map((flag) => FLAG_TEXT[flag] || flag.replaceAll("_", " ")),
  ];
  $("warnings").replaceChildren(...words.map((text) => Object.assign(document.createElement("li"), { textContent: text })));
  if (job.status === "succeeded") {
    picture($("plot"), `/v1/jobs/${job.id}/plot.png`);
    picture($("overlay"), `/v1/jobs/${job.id}/overlay.png`);
  }
}

async function picture(img, path) {
  try {
    const response = await api(path);
    if (!response.ok) throw new Error(await errorText(response));
    img.src = URL.createObjectURL(await response.blob());
  } catch (error) {
    img.alt = `${img.alt} (not available: ${error.message})`;
  }
}

document.addEventListener("DOMContentLoaded", () => {
  $("hints").addEventListener("submit", startCamera);
  $("record").addEventListener("click", record);
  $("torch").addEventListener("click", toggleTorch);
  $("retry").addEventListener("click", upload);
  $("again").addEventListener("click", () => { show("camera"); });
  if (!apiKey()) {
    // Ask for a key up front only when the service needs one.
    fetch("/v1/jobs?limit=1", { headers: withKey() }).then((r) => { $("key-row").hidden = r.status !== 401; }).catch(() => {});
  }
});
