// Jobs (/jobs): start the pipeline or one job, and follow them live: state, a progress bar,
// elapsed and remaining time, the loss and validation-accuracy curves, the log; cancel.
// Polls every second while something is active, every few seconds otherwise.

import { ApiError } from "./api.js";
import { lineChart } from "./chart.js";
import { jobs, rows } from "./endpoints.js";
import { $, duration, el, replace, title, toast, when } from "./ui.js";

const ACTIVE = new Set(["queued", "running"]);
const STAGE_NAMES = { train_aog_lstm: "AOG-LSTM", train_action_lstm: "Action-LSTM" };
let list = [];
let selectedId = Number(new URLSearchParams(location.search).get("job")) || null;
let lastLogId = 0;
let logJobId = null;
let timer = null;

async function start(kind, params) {
  try {
    const job = await jobs.create(kind, params);
    toast(`Started ${title(kind)} (job #${job.id}).`, "ok");
    select(job.id);
  } catch (err) {
    if (err instanceof ApiError && err.status === 409) {
      const other = err.body?.error?.detail?.job;
      toast(err.message, "error", 8000);
      if (other?.id) select(other.id);
    } else {
      toast(`Not started: ${err.message}`, "error", 8000);
    }
  }
  poll();
}

$("#start-pipeline").addEventListener("click", () => start("pipeline", {}));
$("#start-form").addEventListener("submit", (e) => {
  e.preventDefault();
  const raw = $("#job-params").value.trim();
  let params = {};
  if (raw) {
    try {
      params = JSON.parse(raw);
    } catch (err) {
      toast(`Parameters are not valid JSON: ${err.message}`, "error", 8000);
      $("#job-params").focus();
      return;
    }
    if (!params || typeof params !== "object" || Array.isArray(params)) {
      toast('Parameters must be a JSON object, like {"epochs": 20}.', "error", 8000);
      return;
    }
  }
  start($("#job-kind").value, params);
});

$("#job-cancel").addEventListener("click", async () => {
  if (!selectedId) return;
  try {
    await jobs.cancel(selectedId);
    toast(`Cancel requested for job #${selectedId}.`, "ok");
  } catch (err) {
    toast(err.message, "error");
  }
  poll();
});

function select(id) {
  selectedId = id;
  const url = new URL(location.href);
  url.searchParams.set("job", String(id));
  history.replaceState(null, "", url);
  renderList();
  poll();
}

function renderList() {
  const ol = $("#job-list");
  if (!list.length) {
    replace(ol, el("li", { class: "empty-hint" }, "No jobs yet. Run the pipeline to train the models."));
    return;
  }
  replace(
    ol,
    list.map((j) =>
      el(
        "li",
        {},
        el(
          "button",
          {
            type: "button",
            class: `job-item${j.id === selectedId ? " current" : ""}`,
            "aria-current": j.id === selectedId ? "true" : null,
            "data-job": j.id,
            onclick: () => select(j.id),
          },
          el("span", { class: "job-item-head" }, el("strong", {}, `#${j.id} ${title(j.kind)}`), el("span", { class: `badge badge-${j.state}` }, j.state)),
          el("span", { class: "mini-progress" }, el("span", { style: `width:${Math.round(100 * (j.fraction ?? (j.state === "succeeded" ? 1 : 0)))}%` })),
          el("span", { class: "muted small" }, when(j.created_at)),
        ),
      ),
    ),
  );
}

function historySeries(history) {
  const loss = new Map();
  const acc = new Map();
  for (const h of history || []) {
    const stage = h.stage || "training";
    if (Number.isFinite(h.loss)) {
      if (!loss.has(stage)) loss.set(stage, []);
      loss.get(stage).push([h.step, h.loss]);
    }
    for (const [k, v] of Object.entries(h)) {
      if (!/acc/i.test(k) || !Number.isFinite(v)) continue;
      const name = `${stage}: ${k.replace(/^val_?/, "")}`;
      if (!acc.has(name)) acc.set(name, []);
      acc.get(name).push([h.step, v]);
    }
  }
  // One stage (a single job): the metric's name alone; the pipeline keeps its stage prefix.
  const stages = new Set((history || []).map((h) => h.stage || "training"));
  const short = (name) => {
    const [stage, metric] = name.includes(": ") ? name.split(": ") : [name, ""];
    const what = metric
      .replace(/accuracy/g, "acc.")
      .replace(/sequence/g, "seq.")
      .replace(/or_node/g, "or-node");
    const who = STAGE_NAMES[stage] || title(stage);
    if (!metric) return who;
    return stages.size > 1 ? `${who} ${title(what)}` : title(what);
  };
  const toSeries = (m) => [...m].map(([name, points]) => ({ name: short(name), points }));
  return { loss: toSeries(loss), acc: toSeries(acc) };
}

function renderDetail(job) {
  replace($("#detail-h"), `#${job.id} ${title(job.kind)}`);
  replace($("#job-state"), el("span", { class: `badge badge-${job.state}` }, job.cancel_requested && ACTIVE.has(job.state) ? "cancelling" : job.state));
  $("#job-cancel").hidden = !ACTIVE.has(job.state) || job.cancel_requested;
  const p = job.progress || {};
  const frac = job.state === "succeeded" ? 1 : (job.fraction ?? 0);
  const bar = $("#job-progress-bar");
  bar.style.width = `${(100 * frac).toFixed(1)}%`;
  bar.dataset.state = job.state;
  $("#job-progress").setAttribute("aria-valuenow", String(Math.round(100 * frac)));
  const facts = {
    stage: p.stage ? title(p.stage) : "—",
    step: p.total ? `${p.step ?? 0} / ${p.total}` : "—",
    elapsed: duration(job.elapsed_s),
    eta: ACTIVE.has(job.state) ? duration(job.eta_s) : "—",
    loss: Number.isFinite(p.loss) ? p.loss.toFixed(4) : "—",
    attempt: `${job.attempts} of ${job.max_attempts}`,
  };
  for (const [k, v] of Object.entries(facts)) $(`[data-fact="${k}"]`).textContent = v;
  const { loss, acc } = historySeries(p.history);
  lineChart($("#chart-loss"), loss, { empty: "The curve appears after the first epoch" });
  lineChart($("#chart-acc"), acc, { yMin: 0, yMax: 1, format: (v) => `${Math.round(100 * v)}%`, empty: "No validation score yet" });
  const result = $("#job-result");
  if (job.error) {
    replace(result, el("p", { class: "banner banner-error" }, job.error));
  } else if (job.result && job.state === "succeeded") {
    replace(result, el("p", { class: "banner banner-ok" }, "Finished. ", resultText(job.result), " ", el("a", { href: "/models" }, "See the models →")));
  } else {
    replace(result);
  }
  if (job.log?.length) {
    const pre = $("#job-log");
    const atBottom = pre.scrollHeight - pre.scrollTop - pre.clientHeight < 24;
    for (const line of job.log) {
      if (line.id <= lastLogId) continue; // two polls may overlap; each line shows once
      pre.append(document.createTextNode(`${new Date(line.at).toLocaleTimeString()}  ${line.level === "info" ? "" : `[${line.level}] `}${line.message}\n`));
      lastLogId = Math.max(lastLogId, line.id);
    }
    if (atBottom) pre.scrollTop = pre.scrollHeight;
  }
}

function resultText(result) {
  const parts = [];
  for (const [k, v] of Object.entries(result)) {
    if (v && typeof v === "object" && "version" in v) parts.push(`${title(k)} v${v.version}`);
    else if (typeof v === "number" || typeof v === "string") parts.push(`${title(k)}: ${v}`);
  }
  return parts.slice(0, 6).join(" · ");
}

let polling = null;

/** Refresh the list and the selected job; overlapping calls share one refresh. */
function poll() {
  if (!polling) polling = refresh().finally(() => (polling = null));
  return polling;
}

async function refresh() {
  clearTimeout(timer);
  try {
    const r = await jobs.list({ limit: 30 });
    list = rows(r);
    if (!selectedId && list.length) selectedId = list[0].id;
    renderList();
    if (selectedId) {
      if (logJobId !== selectedId) {
        logJobId = selectedId;
        lastLogId = 0;
        $("#job-log").textContent = "";
      }
      const job = await jobs.get(selectedId, lastLogId);
      renderDetail(job);
    }
  } catch (err) {
    toast(`Jobs could not be refreshed: ${err.message}`, "error");
  }
  const anyActive = list.some((j) => ACTIVE.has(j.state));
  timer = setTimeout(poll, anyActive ? 1000 : 5000);
}

poll();
