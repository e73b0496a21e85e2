// The one way the pages talk to the service: JSON over fetch, with the CSRF header and a
// uniform treatment of 401 (sign in again), 403 (not allowed) and 409 (someone else saved).

const csrfMeta = () => document.querySelector('meta[name="csrf-token"]');

/** An HTTP error with the server's readable message and its parsed body. */
export class ApiError extends Error {
  constructor(status, message, body) {
    super(message);
    this.name = "ApiError";
    this.status = status;
    this.body = body;
  }
  get isConflict() {
    return this.status === 409;
  }
}

/** Turn any of the error bodies the service sends into one readable line. */
export function errorMessage(body, status) {
  if (body == null || body === "") return `The server answered ${status}.`;
  if (typeof body === "string") return body;
  // The service's error shape: {"error": {"code", "message", "fields": [{loc, msg, allowed}]}}
  if (body.error && typeof body.error === "object") {
    const e = body.error;
    const fields = (e.fields || [])
      .filter((f) => f.allowed?.length)
      .map((f) => ` (allowed: ${f.allowed.join(", ")})`);
    return (e.message || `The server answered ${status}.`) + (fields[0] || "");
  }
  const detail = body.detail ?? body.error ?? body.message;
  if (typeof detail === "string") return detail;
  if (Array.isArray(detail)) {
    // FastAPI validation errors: [{loc: [...], msg: "..."}]
    return detail
      .map((d) => {
        const loc = Array.isArray(d.loc) ? d.loc.filter((p) => p !== "body").join(".") : "";
        return loc ? `${loc}: ${d.msg}` : d.msg || JSON.stringify(d);
      })
      .join("; ");
  }
  if (detail && typeof detail === "object") {
    return detail.message || detail.problem || JSON.stringify(detail);
  }
  return `The server answered ${status}.`;
}

const listeners = { unauthorized: [], forbidden: [], conflict: [] };

/** Subscribe to a uniform event: "unauthorized" (401), "forbidden" (403), "conflict" (409). */
export function onApiEvent(kind, fn) {
  listeners[kind].push(fn);
}

function emit(kind, err) {
  for (const fn of listeners[kind]) fn(err);
}

/**
 * fetch JSON. `body` is sent as JSON unless it is FormData (uploads). Resolves to the parsed
 * body (null for 204); rejects with ApiError carrying the server's message.
 */
export async function api(method, path, body, { signal, quiet = false } = {}) {
  const headers = { Accept: "application/json" };
  const token = csrfMeta()?.content;
  if (token) headers["X-CSRF-Token"] = token;
  let payload;
  if (body instanceof FormData) {
    payload = body;
  } else if (body !== undefined) {
    headers["Content-Type"] = "application/json";
    payload = JSON.stringify(body);
  }
  let response;
  try {
    response = await fetch(path, {
      method,
      headers,
      body: payload,
      signal,
      credentials: "same-origin",
    });
  } catch (e) {
    if (e.name === "AbortError") throw e;
    throw new ApiError(0, "The service cannot be reached. Check that it is running.", null);
  }
  const text = await response.text();
  let parsed = null;
  if (text) {
    try {
      parsed = JSON.parse(text);
    } catch {
      parsed = text;
    }
  }
  if (response.ok) return parsed;
  let message = errorMessage(parsed, response.status);
  // A 403 reads the same everywhere: what was refused, and why (the role lacks it, or the
  // page's CSRF token is stale). The caller shows it where the action was taken.
  if (response.status === 403) message = `Not allowed: ${message}`;
  const err = new ApiError(response.status, message, parsed);
  if (!quiet) {
    if (response.status === 401) emit("unauthorized", err);
    else if (response.status === 403) emit("forbidden", err);
    else if (response.status === 409) emit("conflict", err);
  }
  throw err;
}

export const get = (path, opts) => api("GET", path, undefined, opts);
export const post = (path, body, opts) => api("POST", path, body, opts);
export const put = (path, body, opts) => api("PUT", path, body, opts);
export const patch = (path, body, opts) => api("PATCH", path, body, opts);
export const del = (path, opts) => api("DELETE", path, undefined, opts);

/** A query string from an object, skipping empty values. */
export function qs(params) {
  const s = new URLSearchParams();
  for (const [k, v] of Object.entries(params || {})) {
    if (v === undefined || v === null || v === "") continue;
    s.set(k, String(v));
  }
  const out = s.toString();
  return out ? `?${out}` : "";
}

// The default reaction to 401; pages handle 403 and 409 where the action was taken (the
// labeler's conflict banner), and may subscribe here too.
onApiEvent("unauthorized", () => {
  const next = encodeURIComponent(location.pathname + location.search);
  location.assign(`/login?next=${next}`);
});
