// spinrate dashboard: plain JavaScript, no build step, talks only to this service's API.
//
// Routes (in the URL fragment): #/ job list, #/new upload form, #/jobs/{id} one job.
// Polling uses conditional requests (If-None-Match → 304), stops while the tab is hidden and
// slows down when nothing is queued or running, so an idle dashboard costs almost nothing.
"use strict";

const LIST_PAGE = 20;
const ACTIVE_POLL_MS = 1500;
const IDLE_POLL_MS = 8000;
const JOB_POLL_MS = 1000;

const FLAG_TEXT = {
  too_few_reliable_points: "few reliable points",
  low_texture: "little texture to follow",
  camera_motion: "the camera moved",
  dropped_frames: "dropped frames",
  duplicated_frames: "duplicated frames",
  view_too_oblique: "view too oblique",
  symmetric_object: "symmetric object",
  aliased: "possibly aliased (too fast for the frame rate)",
  methods_disagree: "the methods disagree",
  no_rotation: "no rotation seen",
  too_few_frames: "too few frames",
  speed_changing: "speed changing during the clip",
  hint_excludes_all: "the expected range excludes every candidate",
};

const ORIGIN_TEXT = {
  measured: "measured",
  symmetry: "same picture after a symmetric turn",
  alias: "alias of the frame rate",
  repeat: "one whole turn per repeat of the picture",
};

// Server error fields → the form control to mark.
const FIELD_INPUT = {
  fps: "fps",
  view_angle_deg: "view-angle",
  expected_rpm: "rpm-min",
  blade_count: "blades",
  window: "window-start",
  method: "method",
};
const ERROR_SLOT = {
  video: "video-error",
  fps: "fps-error",
  "view-angle": "view-angle-error",
  "rpm-min": "rpm-error",
  "rpm-max": "rpm-error",
  blades: "blades-error",
  method: "method-error",
  "window-start": "window-error",
  "window-end": "window-error",
};
const VIDEO_ERRORS = new Set([
  "missing_video", "upload_too_large", "not_a_video", "no_video_stream", "unsupported_codec",
  "empty_file", "corrupt_video", "clip_too_long", "too_many_frames", "too_many_pixels",
  "clip_too_demanding",
]);

const state = {
  jobs: [],
  older: [],
  nextCursor: null,
  listEtag: null,
  listTimer: null,
  listInFlight: false,
  seenStatus: new Map(),
  jobId: null,
  job: null,
  jobEtag: null,
  jobTimer: null,
  uploadKey: null,
  // Picture path → object URL of its fetched image.
  pictures: new Map(),
};

const $ = (id) => document.getElementById(id);

function el(tag, attrs, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === null || value === undefined || value === false) continue;
    if (key === "class") node.className = value;
    else if (key === "text") node.textContent = value;
    else node.setAttribute(key, value === true ? "" : String(value));
  }
  for (const child of children.flat()) {
    if (child === null || child === undefined || child === false) continue;
    node.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return node;
}

function announce(text) {
  const announcer = $("announcer");
  announcer.textContent = "";
  // A fresh text node after a tick makes screen readers repeat identical messages too.
  setTimeout(() => { announcer.textContent = text; }, 50);
}

// ------------------------------------------------------------------ formatting

/** Decimals supported by an uncertainty: two significant digits of it. */
function decimalsFor(uncertainty) {
  if (!(uncertainty > 0) || !isFinite(uncertainty)) return 2;
  return Math.min(4, Math.max(0, 1 - Math.floor(Math.log10(uncertainty))));
}

function rpmText(result) {
  if (!result || typeof result.rpm !== "number") return null;
  const u = result.rpm_uncertainty;
  const d = decimalsFor(u);
  return typeof u === "number"
    ? `${result.rpm.toFixed(d)} ± ${u.toFixed(d)} RPM`
    : `${result.rpm.toFixed(d)} RPM`;
}

function plural(n, one, many) {
  return `${n} ${n === 1 ? one : many}`;
}

/** Short quality notes for a result, e.g. "ambiguous — 3 candidates · dropped frames". */
function resultNotes(result) {
  if (!result) return [];
  const notes = [];
  if (result.status === "ambiguous") {
    notes.push(`ambiguous — ${plural((result.candidates || []).length, "candidate", "candidates")}`);
  } else if (result.status === "failed") {
    notes.push("no speed measured");
  }
  for (const flag of result.flags || []) notes.push(FLAG_TEXT[flag] || flag.replaceAll("_", " "));
  return notes;
}

function timeText(iso) {
  if (!iso) return "";
  const date = new Date(iso);
  return isNaN(date) ? iso : date.toLocaleString();
}

function jobName(job) {
  return (job.input && job.input.filename) || `job ${job.id.slice(0, 8)}`;
}

function badge(status, progress) {
  const label = status === "running" && typeof progress === "number"
    ? `running ${Math.round(progress * 100)}%`
    : status;
  return el("span", { class: `badge badge-${status}`, text: label });
}

// ------------------------------------------------------------------ API key

// apiKey(), withKey(), storeApiKey() and forgetApiKey() come from /dashboard/api-key.js.

/** fetch() with the API key; a 401 asks for a (new) key. */
async function api(path, options = {}) {
  const response = await fetch(path, { ...options, headers: withKey(options.headers) });
  if (response.status === 401) askForKey();
  return response;
}

function askForKey() {
  const form = $("key-form");
  if (!form.hidden) return;
  form.hidden = false;
  $("key-message").textContent = apiKey()
    ? "This API key was refused (unknown or revoked). Enter another."
    : "This service needs an API key. An administrator creates one with `spinrate keys create`.";
  $("api-key").focus();
}

function signIn(event) {
  event.preventDefault();
  const key = $("api-key").value.trim();
  if (!key) return;
  storeApiKey(key);
  $("api-key").value = "";
  $("key-form").hidden = true;
  $("sign-out").hidden = false;
  state.listEtag = null;
  state.jobEtag = null;
  pollList();
  if (state.jobId) pollJob();
}

function signOut() {
  forgetApiKey();
  $("sign-out").hidden = true;
  state.jobs = [];
  state.older = [];
  renderList();
  askForKey();
}

// ------------------------------------------------------------------ job list

async function pollList() {
  clearTimeout(state.listTimer);
  state.listTimer = null;
  if (document.hidden || state.listInFlight) return;
  state.listInFlight = true;
  try {
    const headers = state.listEtag ? { "If-None-Match": state.listEtag } : {};
    const response = await api(`/v1/jobs?limit=${LIST_PAGE}`, { headers, cache: "no-store" });
    if (response.status === 200) {
      state.listEtag = response.headers.get("ETag");
      const body = await response.json();
      state.jobs = body.jobs;
      if (state.older.length === 0) state.nextCursor = body.next_cursor;
      noteTransitions(state.jobs);
      renderList();
    } else if (response.status !== 304) {
      throw new Error(await errorMessage(response));
    }
    $("list-error").hidden = true;
    $("list-updated").textContent = `Checked ${new Date().toLocaleTimeString()}`;
  } catch (error) {
    $("list-error").textContent = `Cannot load the jobs (${error.message}); retrying.`;
    $("list-error").hidden = false;
  } finally {
    state.listInFlight = false;
  }
  const active = state.jobs.some((job) => job.status === "queued" || job.status === "running");
  if (!document.hidden) {
    state.listTimer = setTimeout(pollList, active ? ACTIVE_POLL_MS : IDLE_POLL_MS);
  }
}

/** Announces jobs that finished since the last look (not the ones already finished at load). */
function noteTransitions(jobs) {
  const first = state.seenStatus.size === 0;
  for (const job of jobs) {
    const before = state.seenStatus.get(job.id);
    state.seenStatus.set(job.id, job.status);
    if (first || before === job.status) continue;
    if (job.status === "succeeded") {
      announce(`${jobName(job)} succeeded: ${rpmText(job.result) || "no speed"}.`);
    } else if (job.status === "failed" || job.status === "canceled") {
      announce(`${jobName(job)} ${job.status}.`);
    }
  }
}

function jobItem(job) {
  const rpm = rpmText(job.result);
  const notes = resultNotes(job.result);
  const summary = job.status === "succeeded" ? (rpm || "no speed") : (job.error ? job.error.code : "");
  return el("li", {},
    el("a", {
      class: "job-link",
      href: `#/jobs/${job.id}`,
      "aria-current": job.id === state.jobId ? "true" : null,
      "data-job-id": job.id,
    },
      badge(job.status, job.progress),
      el("span", { class: "job-rpm", text: summary }),
      el("span", { class: "job-name", text: jobName(job) }),
      el("time", { class: "job-time", datetime: job.created_at, text: timeText(job.created_at) }),
      notes.length ? el("span", { class: "job-flags", text: notes.join(" · ") }) : null,
    ));
}

function renderList() {
  const list = $("job-list");
  const all = [...state.jobs];
  const ids = new Set(all.map((job) => job.id));
  for (const job of state.older) if (!ids.has(job.id)) all.push(job);
  // Redrawing must not take keyboard focus away from the link the user is on.
  const focused = list.contains(document.activeElement) ? document.activeElement.dataset.jobId : null;
  list.replaceChildren(...all.map(jobItem));
  if (focused) {
    const link = list.querySelector(`[data-job-id="${focused}"]`);
    if (link) link.focus();
  }
  $("jobs-empty").hidden = all.length > 0;
  $("older-jobs").hidden = !state.nextCursor;
}

async function loadOlder() {
  if (!state.nextCursor) return;
  const button = $("older-jobs");
  button.disabled = true;
  try {
    const response = await api(
      `/v1/jobs?limit=${LIST_PAGE}&cursor=${encodeURIComponent(state.nextCursor)}`,
      { cache: "no-store" });
    if (!response.ok) throw new Error(await errorMessage(response));
    const body = await response.json();
    state.older.push(...body.jobs);
    state.nextCursor = body.next_cursor;
    renderList();
  } catch (error) {
    $("list-error").textContent = `Cannot load older jobs (${error.message}).`;
    $("list-error").hidden = false;
  } finally {
    button.disabled = false;
  }
}

// ------------------------------------------------------------------ one job

async function pollJob() {
  clearTimeout(state.jobTimer);
  state.jobTimer = null;
  const id = state.jobId;
  if (!id || document.hidden) return;
  try {
    const headers = state.jobEtag ? { "If-None-Match": state.jobEtag } : {};
    const response = await api(`/v1/jobs/${encodeURIComponent(id)}`, { headers, cache: "no-store" });
    if (id !== state.jobId) return; // the user moved on meanwhile
    if (response.status === 200) {
      state.jobEtag = response.headers.get("ETag");
      state.job = await response.json();
      renderJob(state.job);
      // Keep the list in step with the job view rather than waiting for its next poll.
      const listed = state.jobs.find((job) => job.id === id);
      if (listed && listed.status !== state.job.status) pollList();
    } else if (response.status === 404) {
      renderMissingJob(id);
      return;
    } else if (response.status !== 304) {
      throw new Error(await errorMessage(response));
    }
  } catch (error) {
    renderJobError(`Cannot load the job (${error.message}); retrying.`);
  }
  const finished = state.job && ["succeeded", "failed", "canceled"].includes(state.job.status);
  if (!finished && id === state.jobId && !document.hidden) {
    state.jobTimer = setTimeout(pollJob, JOB_POLL_MS);
  }
}

function renderMissingJob(id) {
  $("job-heading").textContent = "Job not found";
  $("job-body").replaceChildren(el("p", { text: `There is no job ${id}.` }));
}

function renderJobError(text) {
  let notice = $("job-load-error");
  if (!notice) {
    notice = el("p", { id: "job-load-error", class: "notice notice-error", role: "alert" });
    $("job-body").prepend(notice);
  }
  notice.textContent = text;
}

function factList(pairs) {
  const dl = el("dl", { class: "facts" });
  for (const [term, value] of pairs) {
    if (value === null || value === undefined || value === "") continue;
    dl.append(el("dt", { text: term }), el("dd", { text: value }));
  }
  return dl.children.length ? dl : el("p", { class: "muted", text: "None given." });
}

function num(value, digits, unit) {
  if (typeof value !== "number" || !isFinite(value)) return null;
  return `${value.toFixed(digits)}${unit ? ` ${unit}` : ""}`;
}

function cameraFacts(job) {
  const m = job.metadata || {};
  const clip = (job.input && job.input.clip) || {};
  const exposure = typeof m.exposure_ns === "number" ? `1/${Math.round(1e9 / m.exposure_ns)} s` : null;
  return [
    ["Device", m.device],
    ["Frame rate set", num(m.fps, 2, "fps")],
    ["ISO", num(m.iso, 0)],
    ["Exposure", exposure],
    ["Focus distance", num(m.focus_distance, 2)],
    ["View angle", num(m.view_angle_deg, 1, "°")],
    ["Picture", clip.width ? `${clip.width} × ${clip.height} px` : null],
    ["Rotation metadata", typeof clip.rotation_deg === "number" ? `${clip.rotation_deg}°` : null],
    ["Container / codec", clip.container ? `${clip.container} / ${clip.codec}` : null],
    ["Duration", num(clip.duration_s, 2, "s")],
    ["Frames", clip.frame_count],
    ["Measured frame rate", num(clip.measured_fps, 2, "fps")],
    ["Nominal frame rate", num(clip.nominal_fps, 2, "fps")],
    ["Dropped / duplicated frames", clip.frame_count ? `${clip.dropped_frames} / ${clip.duplicated_frames}` : null],
    ["Upload size", typeof (job.input || {}).size_bytes === "number" ? `${(job.input.size_bytes / 1e6).toFixed(2)} MB` : null],
  ];
}

function hintFacts(job) {
  const m = job.metadata || {};
  const range = m.expected_rpm ? `${m.expected_rpm.min}–${m.expected_rpm.max} RPM` : null;
  const window = Array.isArray(m.window)
    ? `${m.window[0]} s – ${m.window[1] === null ? "end" : `${m.window[1]} s`}`
    : null;
  const roi = m.roi ? `${m.roi.width} × ${m.roi.height} px at (${m.roi.x}, ${m.roi.y})` : null;
  return [
    ["Expected speed", range],
    ["Identical blades", m.blade_count],
    ["Measurement window", window],
    ["Region of interest", roi],
    ["Method", m.method],
  ];
}

function candidatesTable(result) {
  const rows = (result.candidates || []).map((c) => el("tr", {},
    el("td", { class: "num", text: c.rpm.toFixed(2) }),
    el("td", { class: "num", text: c.score.toFixed(3) }),
    el("td", { text: ORIGIN_TEXT[c.origin] || c.origin })));
  if (!rows.length) return el("p", { class: "muted", text: "No candidate speeds." });
  return el("div", { class: "table-wrap" }, el("table", {},
    el("caption", { class: "visually-hidden", text: "Candidate speeds" }),
    el("thead", {}, el("tr", {},
      el("th", { scope: "col", class: "num", text: "Speed (RPM)" }),
      el("th", { scope: "col", class: "num", text: "Score (0–1)" }),
      el("th", { scope: "col", text: "Why a candidate" }))),
    el("tbody", {}, rows)));
}

function methodsTable(result) {
  const methods = result.methods || [];
  const notes = methods.some((method) => method.note);
  const rows = methods.map((method) => {
    const d = decimalsFor(method.rpm_uncertainty);
    return el("tr", {},
      el("th", { scope: "row", text: method.method.replaceAll("_", " ") }),
      el("td", { class: "num", text: typeof method.rpm === "number" ? method.rpm.toFixed(d) : "—" }),
      el("td", { class: "num", text: typeof method.rpm_uncertainty === "number" ? `± ${method.rpm_uncertainty.toFixed(d)}` : "" }),
      notes ? el("td", { text: method.note || "" }) : null);
  });
  if (!rows.length) return el("p", { class: "muted", text: "No per-method figures." });
  return el("div", { class: "table-wrap" }, el("table", {},
    el("caption", { class: "visually-hidden", text: "Each method's estimate" }),
    el("thead", {}, el("tr", {},
      el("th", { scope: "col", text: "Method" }),
      el("th", { scope: "col", class: "num", text: "Speed (RPM)" }),
      el("th", { scope: "col", class: "num", text: "Uncertainty" }),
      notes ? el("th", { scope: "col", text: "Note" }) : null)),
    el("tbody", {}, rows)));
}

/**
 * The pictures need the API key, which an <img> cannot send: they are fetched, and shown (and
 * linked) from object URLs, kept per job since a finished job's pictures never change.
 */
function showPicture(img, link, path) {
  const known = state.pictures.get(path);
  if (known) {
    img.src = known;
    link.href = known;
    return;
  }
  api(path).then(async (response) => {
    if (!response.ok) throw new Error(await errorMessage(response));
    const url = URL.createObjectURL(await response.blob());
    state.pictures.set(path, url);
    img.src = url;
    link.href = url;
  }).catch((error) => { img.alt = `${img.alt} (not available: ${error.message})`; });
}

function figures(job) {
  const base = `/v1/jobs/${job.id}`;
  const overlay = el("img", {
        id: "overlay-img",
        alt: "The first analysed frame with the tracked points, their fitted ellipses, the object's ellipse, its rotation centre and the polar ring drawn on it.",
      });
  const plot = el("img", {
        id: "plot-img", width: 1000, height: 1000,
        alt: "Plots of the rotation angle against time with the fitted line and its residual, and of the speed over time with its uncertainty band, the measurement window and each method's estimate.",
      });
  const overlayLink = el("a", {}, overlay);
  const plotLink = el("a", {}, plot);
  showPicture(overlay, overlayLink, `${base}/overlay.png`);
  showPicture(plot, plotLink, `${base}/plot.png`);
  return el("div", { class: "figures" },
    el("figure", {},
      overlayLink,
      el("figcaption", { text: "Where the service looked: green dots are points it kept, orange crosses points it rejected; blue is the object's ellipse, pink the ring compared between frames, yellow the rotation centre." })),
    el("figure", {},
      plotLink,
      el("figcaption", { text: "Angle and speed over time. A straight angle line and a flat residual mean a steady speed measured cleanly." })));
}

function renderJob(job) {
  $("job-heading").textContent = jobName(job);
  const body = [];
  body.push(el("p", { class: "job-meta muted small" },
    `Job ${job.id} · uploaded ${timeText(job.created_at)}`,
    job.finished_at ? ` · finished ${timeText(job.finished_at)}` : ""));

  const statusRow = el("div", { class: "status-row" },
    el("span", { id: "job-status", class: `badge badge-${job.status}`, text: job.status }));
  if (job.status === "queued" || job.status === "running") {
    statusRow.append(el("progress", {
      max: 1, value: job.progress || 0,
      "aria-label": `Measurement progress ${Math.round((job.progress || 0) * 100)}%`,
    }));
    const cancel = el("button", { type: "button", class: "danger", id: "cancel-button", text: job.cancel_requested ? "Canceling…" : "Cancel job" });
    cancel.disabled = job.cancel_requested;
    cancel.addEventListener("click", () => cancelJob(job.id, cancel));
    statusRow.append(cancel);
  }
  body.push(statusRow);

  // Judged at upload from the metadata and the clip: why this measurement may be poor.
  const captureWarnings = job.warnings || [];
  if (captureWarnings.length) {
    body.push(el("h3", { text: "How the clip was filmed" }),
      el("ul", { class: "flag-list", id: "capture-warnings" }, captureWarnings.map((w) =>
        el("li", { "data-code": w.code, text: w.message }))));
  }

  if (job.status === "succeeded" && job.result) {
    const result = job.result;
    const d = decimalsFor(result.rpm_uncertainty);
    if (typeof result.rpm === "number") {
      body.push(el("p", { class: "rpm-big" },
        el("span", { id: "job-rpm", text: result.rpm.toFixed(d) }),
        typeof result.rpm_uncertainty === "number" ? ` ± ${result.rpm_uncertainty.toFixed(d)} ` : " ",
        el("abbr", { class: "unit", title: "revolutions per minute", text: "RPM" })));
    } else {
      body.push(el("p", { class: "rpm-big", id: "job-rpm", text: "No speed measured" }));
    }
    const verdict = {
      ok: "One speed explains the clip.",
      ambiguous: `Ambiguous — ${plural((result.candidates || []).length, "candidate speed explains", "candidate speeds explain")} the clip; a hint (expected speed or blade count) can decide.`,
      failed: "The clip does not show a measurable rotation; see the flags.",
    }[result.status];
    if (verdict) body.push(el("p", { class: `verdict verdict-${result.status}`, text: verdict }));
    if (typeof result.rpm_change_per_s === "number" && Math.abs(result.rpm_change_per_s) >= 0.005) {
      body.push(el("p", { class: "muted", text: `Speed change: ${result.rpm_change_per_s > 0 ? "+" : ""}${result.rpm_change_per_s.toFixed(2)} RPM per second.` }));
    }
    const flags = result.flags || [];
    if (flags.length) {
      body.push(el("h3", { text: "Warnings" }),
        el("ul", { class: "flag-list" }, flags.map((f) => el("li", { text: FLAG_TEXT[f] || f }))));
    }
    body.push(figures(job));
    body.push(el("h3", { text: "Candidate speeds" }), candidatesTable(result));
    body.push(el("h3", { text: "Methods" }), methodsTable(result));
  } else if (job.status === "failed" && job.error) {
    body.push(el("div", { class: "error-box", role: "note" },
      el("p", {}, el("strong", { text: "The measurement failed: " }), job.error.message),
      el("p", { class: "small" }, "Code: ", el("code", { text: job.error.code }))));
  } else if (job.status === "canceled") {
    body.push(el("p", { text: "This job was canceled before it finished." }));
  } else {
    body.push(el("p", { class: "muted", text: job.status === "queued" ? "Waiting for a worker…" : "Measuring…" }));
  }

  body.push(el("h3", { text: "Camera and clip" }), factList(cameraFacts(job)));
  body.push(el("h3", { text: "Hints given" }), factList(hintFacts(job)));
  if (job.status === "succeeded") {
    body.push(el("p", {}, el("a", { href: `/v1/jobs/${job.id}/diagnostics`, text: "All diagnostics (JSON)" })));
  }
  const jobBody = $("job-body");
  const focused = jobBody.contains(document.activeElement) ? document.activeElement.id : "";
  jobBody.replaceChildren(...body);
  if (focused && $(focused)) $(focused).focus();
  for (const link of document.querySelectorAll(".job-link")) {
    link.setAttribute("aria-current", link.dataset.jobId === job.id ? "true" : "false");
  }
}

async function cancelJob(id, button) {
  button.disabled = true;
  try {
    const response = await api(`/v1/jobs/${encodeURIComponent(id)}/cancel`, { method: "POST" });
    if (!response.ok) throw new Error(await errorMessage(response));
    announce("Cancel requested.");
  } catch (error) {
    renderJobError(`Cannot cancel: ${error.message}`);
    button.disabled = false;
  }
  pollJob();
  pollList();
}

// ------------------------------------------------------------------ upload

function value(id) {
  const text = $(id).value.trim();
  return text === "" ? null : Number(text);
}

function clearErrors() {
  for (const slot of new Set(Object.values(ERROR_SLOT))) {
    $(slot).hidden = true;
    $(slot).textContent = "";
  }
  for (const control of Object.keys(ERROR_SLOT)) $(control).removeAttribute("aria-invalid");
}

function showFieldError(control, message) {
  $(control).setAttribute("aria-invalid", "true");
  const slot = $(ERROR_SLOT[control]);
  slot.textContent = message;
  slot.hidden = false;
}

/** The metadata part from the form, or the first problem found. */
function formMetadata() {
  const problems = [];
  const meta = {};
  const number = (id, key, check, message) => {
    const v = value(id);
    if (v === null) return;
    if (!isFinite(v) || !check(v)) problems.push([id, message]);
    else meta[key] = v;
  };
  number("fps", "fps", (v) => v > 0 && v <= 10000, "A frame rate above 0 and at most 10000.");
  number("view-angle", "view_angle_deg", (v) => v >= 0 && v < 90, "An angle from 0 up to (not including) 90°.");
  number("blades", "blade_count", (v) => Number.isInteger(v) && v >= 1 && v <= 360, "A whole number from 1 to 360.");
  const lo = value("rpm-min");
  const hi = value("rpm-max");
  if (lo !== null || hi !== null) {
    if (lo === null || hi === null) problems.push([lo === null ? "rpm-min" : "rpm-max", "Give both bounds of the expected speed."]);
    else if (!(lo >= 0 && hi > lo)) problems.push(["rpm-max", "The upper bound must be above the lower one (both ≥ 0)."]);
    else meta.expected_rpm = { min: lo, max: hi };
  }
  const start = value("window-start");
  const end = value("window-end");
  if (start !== null || end !== null) {
    const from = start === null ? 0 : start;
    if (!(from >= 0) || (end !== null && !(end > from))) problems.push(["window-end", "The window must end after it starts (seconds ≥ 0)."]);
    else meta.window = [from, end];
  }
  if ($("method").value) meta.method = $("method").value;
  return { meta, problems };
}

function randomKey() {
  const bytes = new Uint8Array(16);
  crypto.getRandomValues(bytes);
  return `dashboard-${Array.from(bytes, (b) => b.toString(16).padStart(2, "0")).join("")}`;
}

function submitUpload(event) {
  event.preventDefault();
  clearErrors();
  const status = $("upload-status");
  const file = $("video").files[0];
  const { meta, problems } = formMetadata();
  if (!file) problems.unshift(["video", "Choose a video clip to measure."]);
  if (problems.length) {
    for (const [control, message] of problems) showFieldError(control, message);
    status.textContent = "Please correct the marked fields.";
    $(problems[0][0]).focus();
    return;
  }
  const form = new FormData();
  form.append("video", file, file.name);
  if (Object.keys(meta).length) {
    form.append("metadata", new Blob([JSON.stringify(meta)], { type: "application/json" }));
  }
  // One key per logical upload: a retry after a lost answer cannot create a second job.
  state.uploadKey = state.uploadKey || randomKey();
  const xhr = new XMLHttpRequest();
  const button = $("upload-button");
  const progress = $("upload-progress");
  xhr.open("POST", "/v1/jobs");
  xhr.setRequestHeader("Idempotency-Key", state.uploadKey);
  if (apiKey()) xhr.setRequestHeader("Authorization", `Bearer ${apiKey()}`);
  xhr.responseType = "json";
  xhr.upload.addEventListener("progress", (e) => {
    if (e.lengthComputable) progress.value = e.loaded / e.total;
  });
  xhr.addEventListener("load", () => {
    button.disabled = false;
    progress.hidden = true;
    const body = xhr.response;
    if (xhr.status === 202 && body && body.id) {
      state.uploadKey = null;
      $("upload-form").reset();
      status.textContent = `Uploaded ${file.name}; measuring.`;
      state.listEtag = null;
      pollList();
      location.hash = `#/jobs/${body.id}`;
      return;
    }
    const error = (body && body.error) || { code: `http_${xhr.status}`, message: `the service answered ${xhr.status}` };
    if (xhr.status === 401) askForKey();
    // A refused upload is final for this content: the next attempt is a new request.
    if (xhr.status >= 400 && xhr.status < 500) state.uploadKey = null;
    let control = null;
    if (VIDEO_ERRORS.has(error.code)) control = "video";
    else if (error.field && FIELD_INPUT[error.field]) control = FIELD_INPUT[error.field];
    if (control) {
      showFieldError(control, error.message);
      $(control).focus();
    }
    status.textContent = `Not accepted: ${error.message} (${error.code}).`;
  });
  xhr.addEventListener("error", () => {
    button.disabled = false;
    progress.hidden = true;
    status.textContent = "The upload did not reach the service. Check the connection and press Upload again.";
  });
  button.disabled = true;
  progress.value = 0;
  progress.hidden = false;
  status.textContent = `Uploading ${file.name}…`;
  xhr.send(form);
}

async function errorMessage(response) {
  try {
    const body = await response.json();
    if (body && body.error) return `${body.error.message} (${body.error.code})`;
  } catch (_) { /* not JSON */ }
  return `HTTP ${response.status}`;
}

// ------------------------------------------------------------------ routing

function route() {
  const hash = location.hash || "#/";
  // In-page anchors (the skip link's #main) are not routes.
  if (!hash.startsWith("#/")) return;
  const match = /^#\/jobs\/([0-9a-fA-F-]{36})$/.exec(hash);
  const view = match ? "job" : hash === "#/new" ? "new" : "list";
  const previous = document.body.dataset.view;
  document.body.dataset.view = view;
  if (view === "job") {
    const id = match[1].toLowerCase();
    if (id !== state.jobId) {
      state.jobId = id;
      state.job = null;
      state.jobEtag = null;
      $("job-heading").textContent = "Loading job…";
      $("job-body").replaceChildren();
    }
    pollJob();
  } else {
    state.jobId = null;
    clearTimeout(state.jobTimer);
    for (const link of document.querySelectorAll(".job-link")) link.setAttribute("aria-current", "false");
  }
  // Move focus to what the route shows, so keyboard and screen-reader users land on it.
  if (previous !== view || view === "job") {
    const target = view === "job" ? $("job-heading") : view === "new" ? $("upload-heading") : null;
    if (target && previous) target.focus();
  }
}

document.addEventListener("visibilitychange", () => {
  if (!document.hidden) {
    pollList();
    if (state.jobId) pollJob();
  }
});
window.addEventListener("hashchange", route);
document.addEventListener("DOMContentLoaded", () => {
  $("upload-form").addEventListener("submit", submitUpload);
  $("older-jobs").addEventListener("click", loadOlder);
  $("key-form").addEventListener("submit", signIn);
  $("sign-out").addEventListener("click", signOut);
  $("sign-out").hidden = !apiKey();
  // A changed clip or hint is a new logical upload.
  $("upload-form").addEventListener("input", () => { state.uploadKey = null; });
  route();
  pollList();
});
