// The API key of this browser, shared by the dashboard and the capture page (same origin). It
// is kept in the browser's storage and sent in a header, never a cookie, so another site's page
// cannot make this browser use it.
"use strict";

const KEY_STORAGE = "spinrate.apiKey";

function apiKey() {
  try { return localStorage.getItem(KEY_STORAGE) || ""; } catch (_) { return ""; }
}

function storeApiKey(key) {
  try { localStorage.setItem(KEY_STORAGE, key); } catch (_) { /* private mode: this page only */ }
}

function forgetApiKey() {
  try { localStorage.removeItem(KEY_STORAGE); } catch (_) { /* nothing stored */ }
}

/** `headers` with the key's Authorization header, when there is a key. */
function withKey(headers = {}) {
  const key = apiKey();
  return key ? { ...headers, Authorization: `Bearer ${key}` } : headers;
}
