// Review (/review): generated samples, most uncertain first. Each shows the scene, the task,
// the predicted parse (every or-node's distribution as small bars) and its plan. Accept (A),
// Correct (C: the or-node labeler, pre-filled; saving makes it an annotation), Reject (R).

import { branchText, displayLabel, normalizeAog, walk } from "./aog.js";
import { samples } from "./endpoints.js";
import { SceneView } from "./scene-view.js";
import { $, atomicText, el, pageData, replace, title, toast, typingIn } from "./ui.js";

const data = pageData();
const filters = data.filters;
const counts = { ...data.counts };
const aogs = Object.fromEntries(
  Object.entries(data.tasks).map(([name, t]) => [name, normalizeAog(t.aog)]),
);
// The server embeds the first batch of the queue (most uncertain first) with its scenes; when
// it runs out while more samples match, a reload fetches the next batch.
let queue = data.queue;
let total = data.matching;
let index = 0;
let busy = false;
let view = null;

sessionStorage.setItem("review-query", location.search);

function renderCounts() {
  for (const node of document.querySelectorAll("[data-count]")) {
    node.querySelector("dd").textContent = String(counts[node.dataset.count] ?? 0);
  }
  replace($("#queue-left"), `${total} left`);
}

function renderQueue() {
  renderCounts();
  const list = $("#queue");
  if (!queue.length) {
    replace(list, el("li", { class: "empty-hint" }, "Nothing to review with these filters."));
    return;
  }
  replace(
    list,
    queue.map((s, i) =>
      el(
        "li",
        {},
        el(
          "button",
          {
            type: "button",
            class: `queue-item${i === index ? " current" : ""}`,
            "aria-current": i === index ? "true" : null,
            "data-sample": s.id,
            onclick: () => {
              index = i;
              renderQueue();
              show();
            },
          },
          el("span", { class: "queue-task" }, title(s.task)),
          el("span", { class: "queue-scene muted small" }, `scene #${s.scene_id}`),
          el(
            "span",
            { class: "unc", title: `uncertainty ${fmt(s.uncertainty)} nats` },
            el("span", { class: "unc-bar", style: `width:${Math.min(100, (100 * s.uncertainty) / Math.LN2)}%` }),
          ),
          el("span", { class: "unc-text small" }, fmt(s.uncertainty)),
          s.reasons && s.reasons.length > 1
            ? el("span", { class: "queue-reason muted small" }, s.reasons[0])
            : null,
        ),
      ),
    ),
  );
  list.querySelector(".current")?.scrollIntoView?.({ block: "nearest" });
}

const fmt = (x) => (typeof x === "number" ? x.toFixed(3) : "—");

function show() {
  const s = queue[index];
  const buttons = ["#accept", "#correct", "#reject"].map((q) => $(q));
  for (const b of buttons) b.disabled = !s;
  if (!s) {
    replace($("#sample-title"), total ? "Loading more…" : "All done here");
    replace($("#sample-meta"), total ? "" : "No sample left with these filters.");
    replace($("#parse"));
    replace($("#review-plan"));
    replace($("#sample-reasons"));
    if (view) view.setScene([], { x: 0.5, y: 1 });
    return;
  }
  replace($("#sample-title"), `${title(s.task)} · scene #${s.scene_id}`);
  replace(
    $("#sample-meta"),
    `uncertainty ${fmt(s.uncertainty)} nats · ${s.review_state}`,
    s.model ? ` · ${s.model.kind} v${s.model.version}` : "",
  );
  replace(
    $("#sample-reasons"),
    ...(s.reasons || []).map((r) => el("li", {}, r)),
  );
  renderParse(s);
  const sc = data.scenes[s.scene_id];
  if (!sc) return;
  const stage = $("#stage");
  stage.replaceChildren();
  view = new SceneView(stage, {
    width: sc.width,
    height: sc.height,
    imageUrl: sc.image_url,
    classes: data.classes,
    classAttrs: data.class_attrs,
    label: `Scene ${s.scene_id} with the predicted plan`,
  });
  view.setScene(sc.objects, sc.agent);
  view.setPlan(planSteps(s));
}

function planSteps(s) {
  return (s.plan || []).map((p) => {
    if (typeof p === "string") {
      const m = /^(\w+)\((\w+)\)$/.exec(p);
      return m ? { action: m[1], object: m[2] } : { action: p, object: "" };
    }
    return p;
  });
}

function renderParse(s) {
  const aog = aogs[s.task];
  const list = $("#parse");
  if (!aog) {
    replace(list, el("li", { class: "error-text" }, `Unknown task ${s.task}.`));
    return;
  }
  const w = walk(aog, s.choices || []);
  replace(
    list,
    w.orNodes.map((node, k) => {
      const dist = s.distributions?.[k] || [];
      const chosen = s.choices[k];
      return el(
        "li",
        { class: "parse-item" },
        el("div", { class: "parse-head" }, el("span", { class: "or-no" }, String(k + 1)), el("strong", { title: aog.nodes[node].label }, displayLabel(aog.nodes[node].label))),
        el(
          "ul",
          { class: "dist" },
          aog.nodes[node].children.map((_, b) =>
            el(
              "li",
              { class: `dist-row${b === chosen ? " chosen" : ""}` },
              el("span", { class: "dist-label" }, branchText(aog, node, b)),
              el("span", { class: "dist-bar-wrap" }, el("span", { class: "dist-bar", style: `width:${Math.round(100 * (dist[b] ?? 0))}%` })),
              el("span", { class: "dist-p" }, dist[b] === undefined ? "—" : `${Math.round(100 * dist[b])}%`),
            ),
          ),
        ),
      );
    }),
  );
  replace(
    $("#review-plan"),
    planSteps(s).map((p, i) =>
      el("li", { class: `plan-step${p.action === "task_fail" ? " fail" : ""}` }, el("span", { class: "step-no" }, String(i + 1)), el("code", {}, atomicText(p))),
    ),
  );
}

async function decide(action) {
  const s = queue[index];
  if (!s || busy) return;
  if (action === "correct") {
    location.assign(`/scenes/${s.scene_id}/tasks/${encodeURIComponent(s.task)}?sample=${s.id}`);
    return;
  }
  busy = true;
  try {
    const r = await samples.review(s.id, action, s.version, { reviewer: data.user || "" });
    const newState = r?.review_state ?? (action === "accept" ? "accepted" : "rejected");
    counts[s.review_state] = Math.max(0, (counts[s.review_state] ?? 0) - 1);
    counts[newState] = (counts[newState] ?? 0) + 1;
    toast(`${action === "accept" ? "Accepted" : "Rejected"}: ${title(s.task)}, scene #${s.scene_id}`, "ok", 1500);
    if (filters.state && filters.state !== newState) {
      queue.splice(index, 1);
      total = Math.max(0, total - 1);
      if (index >= queue.length) index = Math.max(0, queue.length - 1);
    } else {
      queue[index] = { ...s, ...(r || {}), review_state: newState };
      index = Math.min(index + 1, queue.length - 1);
    }
    renderQueue();
    if (!queue.length && total > 0) location.reload();
    else show();
  } catch (err) {
    toast(`Not recorded: ${err.message}`, "error", 8000);
  } finally {
    busy = false;
  }
}

$("#accept").addEventListener("click", () => decide("accept"));
$("#correct").addEventListener("click", () => decide("correct"));
$("#reject").addEventListener("click", () => decide("reject"));

document.addEventListener("keydown", (e) => {
  if (typingIn(e) || e.ctrlKey || e.metaKey || e.altKey) return;
  const k = e.key.toLowerCase();
  if (k === "a") decide("accept");
  else if (k === "c") decide("correct");
  else if (k === "r") decide("reject");
  else if (k === "j" || k === "k") {
    if (!queue.length) return;
    index = Math.max(0, Math.min(queue.length - 1, index + (k === "j" ? 1 : -1)));
    renderQueue();
    show();
  }
});

renderQueue();
show();
