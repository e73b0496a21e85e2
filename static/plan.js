// Try it (/plan): a stored scene or pasted scene JSON plus a task -> POST /plan -> the plan,
// drawn on the image one step at a time (Prev / Play / Next, or the arrow keys).

import { ApiError } from "./api.js";
import { plan as requestPlan, scenes } from "./endpoints.js";
import { SceneView } from "./scene-view.js";
import { $, el, pageData, pct, replace, title, typingIn } from "./ui.js";

const data = pageData();
let scene = data.scene;
let view = null;
let steps = [];
let shown = 0;
let playTimer = null;

function source() {
  return document.querySelector('input[name="source"]:checked').value;
}

for (const r of document.querySelectorAll('input[name="source"]')) {
  r.addEventListener("change", () => {
    $("#stored-field").hidden = source() !== "stored";
    $("#json-field").hidden = source() !== "json";
  });
}

function drawScene(sc) {
  const stage = $("#stage");
  stage.replaceChildren();
  view = new SceneView(stage, {
    width: sc?.width || 640,
    height: sc?.height || 480,
    imageUrl: sc?.image_url || null,
    classes: data.classes,
    classAttrs: data.class_attrs,
    label: "The scene with the plan drawn step by step",
  });
  view.setScene(sc?.objects || [], sc?.agent || { x: 0.5, y: 1 });
}

async function loadStored(id) {
  try {
    scene = await scenes.get(id);
    drawScene(scene);
    clearPlan();
  } catch (err) {
    showError(err.message);
  }
}

$("#scene-pick").addEventListener("change", (e) => loadStored(Number(e.target.value)));
$("#scene-id").addEventListener("change", (e) => {
  const id = Number(e.target.value);
  if (Number.isInteger(id) && id > 0) loadStored(id);
});

function showError(message) {
  const box = $("#plan-error");
  replace(box, message);
  box.hidden = !message;
}

function clearPlan() {
  stop();
  steps = [];
  shown = 0;
  replace($("#plan-meta"));
  renderSteps();
}

function parsedJsonScene() {
  const text = $("#scene-json").value;
  let sc;
  try {
    sc = JSON.parse(text);
  } catch (err) {
    throw new Error(`The scene is not valid JSON: ${err.message}`);
  }
  if (!sc || typeof sc !== "object" || !Array.isArray(sc.objects)) {
    throw new Error('The scene needs an "objects" list, e.g. {"objects": [{"class": "cup", "bbox": [0.1, 0.5, 0.08, 0.12]}]}.');
  }
  return sc;
}

$("#plan-form").addEventListener("submit", async (e) => {
  e.preventDefault();
  showError("");
  let body;
  try {
    if (source() === "json") {
      body = parsedJsonScene();
      drawScene({ ...body, width: 640, height: 480 });
    } else {
      if (!scene) throw new Error("There is no stored scene yet: paste a scene JSON instead.");
      body = { objects: scene.objects, agent: scene.agent };
    }
  } catch (err) {
    showError(err.message);
    clearPlan();
    return;
  }
  $("#plan-go").disabled = true;
  try {
    const r = await requestPlan($("#plan-task").value, body, $("#plan-decoder").value);
    steps = r.plan || [];
    shown = Math.min(1, steps.length);
    replace(
      $("#plan-meta"),
      el("span", { class: `badge ${r.feasible ? "badge-accepted" : "badge-rejected"}` }, r.feasible ? "feasible" : "infeasible"),
      " ",
      el("span", { class: `badge ${r.valid_parse ? "badge-accepted" : "badge-pending"}` }, r.valid_parse ? "valid parse" : "not a parse of the AOG"),
      ` · ${r.decoder} · ${r.model?.kind ?? ""} v${r.model?.version ?? "?"}`,
    );
    renderSteps();
    play();
  } catch (err) {
    let msg = err.message;
    if (err instanceof ApiError && err.status === 503) {
      msg = `${err.message} — start it on the Jobs page.`;
    }
    showError(msg);
    clearPlan();
  } finally {
    $("#plan-go").disabled = false;
  }
});

function renderSteps() {
  view?.setPlan(steps, { upTo: shown, current: shown || null });
  replace(
    $("#plan-list"),
    steps.map((s, i) =>
      el(
        "li",
        {
          class: `plan-step${i < shown ? " shown" : ""}${i === shown - 1 ? " latest" : ""}${s.action === "task_fail" ? " fail" : ""}`,
          "data-step": i + 1,
        },
        el("span", { class: "step-no" }, String(i + 1)),
        el("code", {}, `${s.action}(${s.object})`),
        s.p !== undefined ? el("span", { class: "step-p muted small", title: "the model's probability" }, pct(s.p)) : null,
      ),
    ),
  );
  replace($("#step-pos"), steps.length ? `step ${shown} of ${steps.length}` : "No plan yet");
  $("#step-prev").disabled = shown <= 1;
  $("#step-next").disabled = shown >= steps.length;
  $("#step-play").disabled = !steps.length;
}

function step(d) {
  stop();
  shown = Math.max(steps.length ? 1 : 0, Math.min(steps.length, shown + d));
  renderSteps();
}

function stop() {
  clearInterval(playTimer);
  playTimer = null;
  $("#step-play").textContent = "▶ Play";
}

function play() {
  stop();
  if (shown >= steps.length) shown = Math.min(1, steps.length);
  $("#step-play").textContent = "❚❚ Pause";
  renderSteps();
  playTimer = setInterval(() => {
    if (shown >= steps.length) {
      stop();
      return;
    }
    shown += 1;
    renderSteps();
  }, 600);
}

$("#step-prev").addEventListener("click", () => step(-1));
$("#step-next").addEventListener("click", () => step(1));
$("#step-play").addEventListener("click", () => (playTimer ? stop() : play()));
document.addEventListener("keydown", (e) => {
  if (typingIn(e)) return;
  if (e.key === "ArrowLeft") step(-1);
  else if (e.key === "ArrowRight") step(1);
  else if (e.key === " " && steps.length && !(e.target instanceof HTMLButtonElement)) {
    e.preventDefault();
    if (playTimer) stop();
    else play();
  }
});

drawScene(scene);
renderSteps();
if (data.task) $("#plan-task").value = data.task;
document.title = `Try it${data.task ? `: ${title(data.task)}` : ""} · aogplan`;
