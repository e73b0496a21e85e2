// The service's REST API as the pages use it: the one place that knows URLs and shapes.

import { get, patch, post, qs } from "./api.js";

export const scenes = {
  list: (params) => get(`/api/scenes${qs(params)}`),
  get: (id) => get(`/api/scenes/${id}`),
  // Optimistic concurrency: the version the edit was based on; a stale one gets 409.
  saveObjects: (id, version, objects, agent) =>
    patch(`/api/scenes/${id}`, { version, objects, agent }, { quiet: true }),
  upload: (file, fields = {}) => {
    const form = new FormData();
    form.append("image", file, file.name);
    for (const [k, v] of Object.entries(fields)) if (v) form.append(k, v);
    return post("/api/scenes/upload", form);
  },
};

export const annotations = {
  list: (params) => get(`/api/annotations${qs(params)}`),
  save: (body) => post("/api/annotations", body),
};

export const tasks = {
  list: () => get("/api/tasks"),
  get: (name) => get(`/api/tasks/${encodeURIComponent(name)}`),
};

export const samples = {
  list: (params) => get(`/api/samples${qs(params)}`),
  get: (id) => get(`/api/samples/${id}`),
  // action: accept | correct (with choices: they become an annotation) | reject. `version` is
  // the one read, so two reviewers never overwrite each other silently (409).
  review: (id, action, version, { choices, reviewer } = {}) =>
    post(`/api/samples/${id}/review`, { action, version, choices, reviewer }),
};

export const jobs = {
  list: (params) => get(`/api/jobs${qs(params)}`),
  get: (id, logAfter = 0) => get(`/api/jobs/${id}${qs({ log_after: logAfter || undefined })}`),
  create: (kind, params) => post("/api/jobs", { kind, params }),
  cancel: (id) => post(`/api/jobs/${id}/cancel`),
};

export const models = {
  list: (params) => get(`/api/models${qs(params)}`),
  get: (kind, version) => get(`/api/models/${kind}/${version}`),
  activate: (kind, version) => post(`/api/models/${kind}/${version}/activate`),
};

export const plan = (task, scene, decoder) => post("/plan", { task, scene, decoder });

/** A list response: `{data, count}` (the API's XsPublic) or a bare array. */
export const rows = (r) => (Array.isArray(r) ? r : (r?.data ?? r?.items ?? []));
export const count = (r) => (Array.isArray(r) ? r.length : (r?.count ?? rows(r).length));
