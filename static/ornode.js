// Or-node labeling (/scenes/{id}/tasks/{task}): walk the task's AOG or-node by or-node in
// depth-first order, choose one branch each (click, or 1/2/3 then Enter), watch the plan grow
// on the image and beside it, save -> the next scene without an annotation for this task.
// A model's parse, where one exists, pre-fills each choice with its probability.

import { ApiError } from "./api.js";
import { branchText, drawAog, layout, normalizeAog, walk } from "./aog.js";
import { annotations, samples } from "./endpoints.js";
import { SceneView } from "./scene-view.js";
import { $, el, pageData, pct, replace, title, toast, typingIn } from "./ui.js";

const data = pageData();
const scene = data.scene;
const task = data.task;
const aog = normalizeAog(task.aog);
const lay = layout(aog);
const suggestion = data.suggestion;
const existing = data.annotation;

const view = new SceneView($("#stage"), {
  width: scene.width,
  height: scene.height,
  imageUrl: scene.image_url,
  classes: data.classes,
  classAttrs: data.class_attrs,
  label: `Scene ${scene.id}, the plan drawn step by step`,
});
view.setScene(scene.objects, scene.agent);

// The model's parse: or-node -> {branch, dist}. Its distributions are listed in the order of
// the or-nodes its own choices visit.
const suggested = new Map();
if (suggestion?.choices) {
  const w = walk(aog, suggestion.choices);
  w.orNodes.forEach((node, k) => {
    const dist = suggestion.distributions?.[k] || [];
    suggested.set(node, { branch: suggestion.choices[k], p: dist[suggestion.choices[k]], dist });
  });
}

// Correcting a generated sample starts from its parse: the reviewer changes only what is wrong.
let choices = data.correcting && suggestion?.choices ? [...suggestion.choices]
  : existing ? [...existing.choices] : [];
// What the annotator chose at each or-node, kept when they step back so it can be re-confirmed.
const memory = new Map();
let pending = null;
let saving = false;
let dirty = false;
let savedVersion = existing?.version ?? null;

function current() {
  return walk(aog, choices);
}

function prefill(w) {
  if (w.next === null) {
    pending = null;
    return;
  }
  if (memory.has(w.next)) pending = memory.get(w.next);
  else if (suggested.has(w.next)) pending = suggested.get(w.next).branch;
  else pending = null;
}

function commitPending() {
  const w = current();
  if (w.next === null || pending === null) return false;
  memory.set(w.next, pending);
  choices.push(pending);
  dirty = true;
  prefill(current());
  render();
  return true;
}

function choose(orNode, branch) {
  const w = current();
  if (orNode === w.next) {
    pending = branch;
    commitPending();
    return;
  }
  // An earlier or-node: change it, then re-apply remembered choices for the or-nodes that
  // follow (they keep their answers unless the change pruned them).
  const k = w.orNodes.indexOf(orNode);
  if (k < 0) return;
  for (let j = 0; j < w.orNodes.length; j++) memory.set(w.orNodes[j], choices[j]);
  memory.set(orNode, branch);
  choices = choices.slice(0, k);
  choices.push(branch);
  for (let guard = 0; guard < aog.nodes.length; guard++) {
    const again = current();
    if (again.next === null || !memory.has(again.next)) break;
    choices.push(memory.get(again.next));
  }
  dirty = true;
  prefill(current());
  render();
}

function back() {
  if (!choices.length) return;
  const w = current();
  const last = w.orNodes[w.orNodes.length - 1];
  memory.set(last, choices[choices.length - 1]);
  choices.pop();
  dirty = true;
  prefill(current());
  render();
}

function selectOrNode(orNode) {
  const w = current();
  const k = w.orNodes.indexOf(orNode);
  if (k < 0) return;
  for (let j = 0; j < w.orNodes.length; j++) memory.set(w.orNodes[j], choices[j]);
  choices = choices.slice(0, k);
  prefill(current());
  render();
}

// ---- rendering -----------------------------------------------------------------------------

const status = $("#save-status");

function setStatus(state, text) {
  status.dataset.state = state;
  status.textContent = text;
}

function render() {
  const w = current();
  drawAog($("#aog"), aog, {
    choices,
    walk: w,
    layout: lay,
    pending,
    suggestion: suggested,
    onChoose: choose,
    onSelectOrNode: selectOrNode,
  });
  renderDecision(w);
  renderPlan(w);
  $("#save").disabled = !w.complete || saving;
  if (dirty && !saving) setStatus("dirty", w.complete ? "Unsaved: ready to save" : "Unsaved");
  // Keep the current or-node in view inside the graph's scroll box.
  const cur = $("#aog .aog-node.current");
  if (cur) cur.scrollIntoView?.({ block: "nearest", inline: "nearest" });
}

function renderDecision(w) {
  const box = $("#decision");
  if (w.error) {
    replace($("#decision-step"), "");
    replace($("#decision-title"), "These choices do not fit the task's graph");
    replace($("#decision-branches"), el("p", { class: "error-text" }, w.error));
    replace($("#decision-help"), "Press Backspace to step back.");
    return;
  }
  if (w.next === null) {
    box.classList.add("complete");
    replace($("#decision-step"), `${w.orNodes.length} or-node${w.orNodes.length === 1 ? "" : "s"} decided`);
    replace($("#decision-title"), "Parse complete");
    replace($("#decision-branches"));
    replace(
      $("#decision-help"),
      "Press Enter to save",
      data.correcting ? " the correction" : " and go to the next scene without an annotation for this task",
      ". Click any numbered or-node in the graph to change it.",
    );
    return;
  }
  box.classList.remove("complete");
  const node = aog.nodes[w.next];
  const sug = suggested.get(w.next);
  replace($("#decision-step"), `Or-node ${w.orNodes.length + 1}`);
  replace($("#decision-title"), node.label);
  replace(
    $("#decision-branches"),
    node.children.map((_, b) => {
      const p = sug?.dist?.[b];
      return el(
        "button",
        {
          type: "button",
          role: "radio",
          class: `branch${pending === b ? " pending" : ""}`,
          "aria-checked": String(pending === b),
          "data-branch": b,
          onclick: () => choose(w.next, b),
        },
        el("kbd", {}, String(b + 1)),
        el("span", { class: "branch-text" }, branchText(aog, w.next, b)),
        p !== undefined
          ? el(
              "span",
              { class: `prob${sug.branch === b ? " suggested" : ""}`, title: "the model's probability" },
              el("span", { class: "prob-bar", style: `width:${Math.round(100 * p)}%` }),
              el("span", { class: "prob-text" }, sug.branch === b ? `model ${pct(p)}` : pct(p)),
            )
          : null,
      );
    }),
  );
  const hint = [];
  if (sug && pending === sug.branch && !memory.has(w.next)) {
    const m = suggestion.model;
    hint.push(`Pre-filled with the model's choice${m ? ` (${m.kind} v${m.version})` : ""}. `);
  }
  hint.push(pending === null ? "Press 1, 2… to choose." : "Enter confirms; 1, 2… change it.");
  replace($("#decision-help"), hint.join(""));
}

function renderPlan(w) {
  const steps = w.plan.map((i) => aog.nodes[i].atomic);
  view.setPlan(steps, { current: steps.length || null });
  const list = $("#plan-list");
  const items = steps.map((s, i) =>
    el(
      "li",
      { class: `plan-step${s.action === "task_fail" ? " fail" : ""}${i === steps.length - 1 ? " latest" : ""}` },
      el("span", { class: "step-no" }, String(i + 1)),
      el("code", {}, `${s.action}(${s.object})`),
    ),
  );
  if (w.next !== null && !w.error) {
    items.push(
      el(
        "li",
        { class: "plan-step pending-step" },
        el("span", { class: "step-no" }, "…"),
        el("span", {}, `decide ${aog.nodes[w.next].label}`),
      ),
    );
  }
  replace(list, items);
  replace($("#plan-count"), w.complete ? `${steps.length} steps` : `${steps.length} so far`);
  list.lastElementChild?.scrollIntoView?.({ block: "nearest" });
}

// ---- saving --------------------------------------------------------------------------------

async function save() {
  const w = current();
  if (!w.complete || saving) return;
  saving = true;
  setStatus("saving", "Saving…");
  $("#save").disabled = true;
  try {
    if (data.correcting && suggestion) {
      await samples.review(suggestion.sample_id, "correct", suggestion.sample_version, {
        choices,
        reviewer: data.user || "",
      });
    } else {
      const body = { scene_id: scene.id, task: task.name, choices, annotator: data.user || "" };
      if (savedVersion !== null) body.version = savedVersion;
      const r = await annotations.save(body);
      savedVersion = r?.version ?? savedVersion;
    }
    dirty = false;
    setStatus("saved", "Saved");
    toast("Saved.", "ok", 1500);
    goNext();
  } catch (err) {
    if (err instanceof ApiError && err.status === 409) {
      setStatus("conflict", "Conflict");
      toast(`Not saved: ${err.message} Reload to see the current version.`, "error", 10000);
    } else {
      setStatus("error", "Not saved");
      toast(`Not saved: ${err.message}`, "error", 8000);
    }
  } finally {
    saving = false;
    render();
  }
}

function goNext() {
  if (data.correcting) {
    location.assign(`/review${sessionStorage.getItem("review-query") || ""}`);
  } else if (data.next_scene_id) {
    location.assign(`/scenes/${data.next_scene_id}/tasks/${encodeURIComponent(task.name)}`);
  } else {
    toast(`Every scene has an annotation for ${title(task.name)}.`, "ok", 6000);
  }
}

$("#save").addEventListener("click", save);
$("#task-switch").addEventListener("change", (e) => {
  location.assign(`/scenes/${scene.id}/tasks/${encodeURIComponent(e.target.value)}`);
});

document.addEventListener("keydown", (e) => {
  if (typingIn(e) || e.altKey || e.metaKey) return;
  const w = current();
  if (e.ctrlKey && e.key === "Enter") {
    e.preventDefault();
    save();
    return;
  }
  if (e.ctrlKey) return;
  if (/^[1-9]$/.test(e.key) && w.next !== null) {
    const b = Number(e.key) - 1;
    if (b < aog.nodes[w.next].children.length) {
      pending = b;
      render();
    }
  } else if ((e.key === "ArrowDown" || e.key === "ArrowUp") && w.next !== null) {
    e.preventDefault();
    const n = aog.nodes[w.next].children.length;
    const d = e.key === "ArrowDown" ? 1 : n - 1;
    pending = pending === null ? 0 : (pending + d) % n;
    render();
  } else if (e.key === "Enter") {
    if (e.target instanceof HTMLButtonElement || e.target instanceof HTMLAnchorElement) return;
    e.preventDefault();
    if (w.complete) save();
    else commitPending();
  } else if (e.key === "Backspace") {
    e.preventDefault();
    back();
  }
});

window.addEventListener("beforeunload", (e) => {
  if (dirty && !saving) e.preventDefault();
});

prefill(current());
render();
if (existing) setStatus("saved", `Saved${existing.annotator ? ` by ${existing.annotator}` : ""}`);
