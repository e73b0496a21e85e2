// The object labeling page (/scenes/{id}): boxes, classes, attribute states and the agent,
// with undo/redo and autosave against the scene's optimistic version. A stale save (409)
// stops autosave and says so; nothing is ever overwritten silently.

import { Autosave } from "./autosave.js";
import { BoxEditor, clampBox } from "./box-editor.js";
import { scenes } from "./endpoints.js";
import { SceneView, classColor, stateText } from "./scene-view.js";
import { $, el, pageData, replace, title, toast, typingIn } from "./ui.js";

const data = pageData();
const scene = data.scene;
const classes = data.classes; // canonical order; keys 1-9 pick the first nine
const classAttrs = data.class_attrs; // {class: {attr: [values, default first]}}

let state = { objects: clone(scene.objects), agent: { ...(scene.agent || { x: 0.5, y: 1 }) } };
let version = scene.version;
let selected = state.objects.length ? 0 : -1;
let mode = "select";
let currentClass = classes.find((c) => !state.objects.some((o) => o.class === c)) || classes[0];
const undoStack = [];
const redoStack = [];

function clone(objects) {
  return objects.map((o) => ({
    class: o.class,
    bbox: [...o.bbox],
    attributes: { ...(o.attributes || {}) },
  }));
}

const view = new SceneView($("#stage"), {
  width: scene.width,
  height: scene.height,
  imageUrl: scene.image_url,
  classes,
  classAttrs,
  editable: true,
  label: `Scene ${scene.id}: drag to draw a box`,
});

new BoxEditor(view, {
  getState: () => state,
  mode: () => mode,
  onSelect: (i) => select(i),
  newBox: (bbox) => {
    const used = new Set(state.objects.map((o) => o.class));
    const cls = used.has(currentClass) ? classes.find((c) => !used.has(c)) : currentClass;
    if (!cls) {
      toast("Every class already has a box: this domain allows one object per class.", "error");
      return null;
    }
    if (cls !== currentClass) toast(`A ${title(currentClass)} exists already; new box is a ${title(cls)}.`);
    return { class: cls, bbox, attributes: {} };
  },
  onCommit: (next, index) => {
    commit(next);
    if (index !== null && index !== undefined) select(index);
  },
});

// ---- state changes: every change is one undo step and schedules a save --------------------

function commit(next) {
  undoStack.push({ objects: clone(state.objects), agent: { ...state.agent } });
  if (undoStack.length > 200) undoStack.shift();
  redoStack.length = 0;
  state = { objects: clone(next.objects), agent: { ...next.agent } };
  if (selected >= state.objects.length) selected = state.objects.length - 1;
  render();
  markDirty();
}

function undo() {
  if (!undoStack.length) return;
  redoStack.push({ objects: clone(state.objects), agent: { ...state.agent } });
  state = undoStack.pop();
  if (selected >= state.objects.length) selected = state.objects.length - 1;
  render();
  markDirty();
}

function redo() {
  if (!redoStack.length) return;
  undoStack.push({ objects: clone(state.objects), agent: { ...state.agent } });
  state = redoStack.pop();
  render();
  markDirty();
}

function select(i) {
  selected = i;
  render();
}

function edit(fn) {
  const next = { objects: clone(state.objects), agent: { ...state.agent } };
  if (fn(next) === false) return;
  commit(next);
}

function setClass(i, cls) {
  if (i < 0 || !state.objects[i]) {
    currentClass = cls;
    render();
    return;
  }
  const other = state.objects.findIndex((o, j) => j !== i && o.class === cls);
  if (other >= 0) {
    toast(`There is already a ${title(cls)} (box ${other + 1}); one object per class.`, "error");
    return;
  }
  currentClass = cls;
  edit((s) => {
    s.objects[i].class = cls;
    // States of the old class do not apply to the new one.
    const allowed = classAttrs[cls] || {};
    s.objects[i].attributes = Object.fromEntries(
      Object.entries(s.objects[i].attributes).filter(([k, v]) => allowed[k]?.includes(v)),
    );
  });
}

function deleteSelected() {
  if (selected < 0) return;
  const i = selected;
  edit((s) => {
    s.objects.splice(i, 1);
  });
  select(Math.min(i, state.objects.length - 1));
}

function nudge(dx, dy, resizeBox) {
  if (selected < 0) return;
  edit((s) => {
    const [x, y, w, h] = s.objects[selected].bbox;
    s.objects[selected].bbox = resizeBox
      ? clampBox([x, y, w + dx, h + dy])
      : clampBox([x + dx, y + dy, w, h]);
  });
}

function addBoxByKeyboard() {
  const used = new Set(state.objects.map((o) => o.class));
  const cls = used.has(currentClass) ? classes.find((c) => !used.has(c)) : currentClass;
  if (!cls) {
    toast("Every class already has a box.", "error");
    return;
  }
  edit((s) => {
    s.objects.push({ class: cls, bbox: [0.4, 0.4, 0.2, 0.2], attributes: {} });
  });
  select(state.objects.length - 1);
}

// ---- saving --------------------------------------------------------------------------------

const autosave = new Autosave({
  statusEl: $("#save-status"),
  snapshot: () => JSON.stringify(state),
  send: async () => {
    const r = await scenes.saveObjects(scene.id, version, state.objects, state.agent);
    version = r?.version ?? version + 1;
  },
  onConflict: (err) => showConflict(err),
});

function markDirty() {
  autosave.changed();
}

async function goWhenSaved(href) {
  autosave.flush();
  for (let i = 0; i < 50 && autosave.state === "saving"; i++) {
    await new Promise((r) => setTimeout(r, 100));
  }
  if (autosave.state === "saved") location.assign(href);
  else toast("This scene is not saved yet: see the state at the top right.", "error");
}

function showConflict(err) {
  const current = err.body?.error?.detail?.current;
  const theirs = current?.scene ?? current;
  replace(
    $("#conflict-text"),
    "Someone else saved this scene",
    theirs?.version ? ` (it is now at version ${theirs.version})` : "",
    " while you were editing. Your latest changes were NOT saved, and nothing of theirs was overwritten.",
    theirs?.objects ? el("span", { class: "conflict-diff" }, ` ${changesText(scene.objects, theirs.objects)}`) : "",
    " Reload to see their version, then redo your change.",
  );
  $("#conflict").hidden = false;
  $("#conflict-reload").focus();
}

// What the other person changed, against the version this page started from.
function changesText(base, theirs) {
  const key = (o) => JSON.stringify([o.bbox, o.attributes || {}]);
  const before = new Map(base.map((o) => [o.class, key(o)]));
  const after = new Map(theirs.map((o) => [o.class, key(o)]));
  const added = [...after.keys()].filter((c) => !before.has(c));
  const removed = [...before.keys()].filter((c) => !after.has(c));
  const changed = [...after.keys()].filter((c) => before.has(c) && before.get(c) !== after.get(c));
  const parts = [];
  if (added.length) parts.push(`added ${added.map(title).join(", ")}`);
  if (removed.length) parts.push(`removed ${removed.map(title).join(", ")}`);
  if (changed.length) parts.push(`changed ${changed.map(title).join(", ")}`);
  return parts.length ? `They ${parts.join("; ")}.` : "Their boxes match the ones you started from.";
}

$("#conflict-reload").addEventListener("click", () => location.reload());
$("#conflict-copy").addEventListener("click", async () => {
  const text = JSON.stringify({ objects: state.objects, agent: state.agent }, null, 2);
  try {
    await navigator.clipboard.writeText(text);
    toast("Your version is on the clipboard.", "ok");
  } catch {
    toast("The clipboard is not available here.", "error");
  }
});

// ---- rendering -----------------------------------------------------------------------------

function render() {
  view.setSelected(selected);
  view.setScene(state.objects, state.agent);
  renderObjectList();
  renderInspector();
  renderClassPicker();
  renderAgent();
  $("#undo").disabled = !undoStack.length;
  $("#redo").disabled = !redoStack.length;
  for (const b of document.querySelectorAll("button[data-mode]")) {
    b.setAttribute("aria-pressed", String(b.dataset.mode === mode));
  }
  $("#stage").dataset.mode = mode;
}

function renderObjectList() {
  const list = $("#object-list");
  if (!state.objects.length) {
    replace(list, el("li", { class: "empty-hint" }, "No boxes yet: drag on the image, or press N."));
    return;
  }
  replace(
    list,
    state.objects.map((o, i) =>
      el(
        "li",
        {},
        el(
          "button",
          {
            type: "button",
            class: `object-row${i === selected ? " selected" : ""}`,
            "aria-pressed": String(i === selected),
            "data-object": o.class,
            onclick: () => select(i),
          },
          el("span", { class: "swatch", style: `background:${classColor(classes, o.class)}` }),
          el("span", { class: "object-name" }, title(o.class)),
          el("span", { class: "object-states" }, stateText(o, classAttrs)),
        ),
      ),
    ),
  );
}

function renderInspector() {
  const box = $("#inspector");
  const o = state.objects[selected];
  if (!o) {
    replace(box, el("p", { class: "muted" }, "Select a box to edit its class and states."));
    return;
  }
  const attrs = classAttrs[o.class] || {};
  const groups = Object.entries(attrs).map(([key, values]) =>
    el(
      "fieldset",
      { class: "attr-group" },
      el("legend", {}, title(key)),
      values.map((v, j) => {
        const id = `attr-${key}-${v}`;
        const current = o.attributes?.[key] ?? values[0];
        return el(
          "label",
          { class: "radio", for: id },
          el("input", {
            type: "radio",
            id,
            name: `attr-${key}`,
            value: v,
            checked: current === v,
            onchange: () =>
              edit((s) => {
                if (j === 0) delete s.objects[selected].attributes[key];
                else s.objects[selected].attributes[key] = v;
              }),
          }),
          el("span", {}, title(v)),
          j === 0 ? el("span", { class: "default-tag" }, "default") : null,
        );
      }),
    ),
  );
  const [x, y, w, h] = o.bbox;
  replace(
    box,
    el("div", { class: "inspector-head" },
      el("span", { class: "swatch", style: `background:${classColor(classes, o.class)}` }),
      el("strong", {}, title(o.class)),
      el("button", { type: "button", class: "btn btn-small btn-danger", id: "delete-box", onclick: deleteSelected, title: "Delete (Del)" }, "Delete"),
    ),
    el("p", { class: "bbox-text muted" }, `x ${x.toFixed(3)} · y ${y.toFixed(3)} · w ${w.toFixed(3)} · h ${h.toFixed(3)}`),
    groups.length ? groups : el("p", { class: "muted" }, `A ${title(o.class)} has no states.`),
  );
}

function renderClassPicker() {
  const q = $("#class-search").value.trim().toLowerCase().replaceAll(" ", "_");
  const used = new Map(state.objects.map((o, i) => [o.class, i]));
  const target = state.objects[selected]?.class ?? currentClass;
  const items = classes
    .map((c, i) => ({ c, i }))
    .filter(({ c }) => !q || c.includes(q));
  replace(
    $("#class-list"),
    items.map(({ c, i }) =>
      el(
        "li",
        {},
        el(
          "button",
          {
            type: "button",
            class: `class-btn${c === target ? " current" : ""}`,
            "data-class": c,
            "aria-pressed": String(c === target),
            onclick: () => setClass(selected, c),
            title: used.has(c) && used.get(c) !== selected ? "already in this scene" : "",
          },
          i < 9 ? el("kbd", {}, String(i + 1)) : el("span", { class: "kbd-blank" }),
          el("span", { class: "swatch", style: `background:${classColor(classes, c)}` }),
          el("span", {}, title(c)),
          used.has(c) ? el("span", { class: "used-mark", "aria-label": "in scene" }, "✓") : null,
        ),
      ),
    ),
  );
}

function renderAgent() {
  const ax = $("#agent-x");
  const ay = $("#agent-y");
  if (document.activeElement !== ax) ax.value = state.agent.x.toFixed(3);
  if (document.activeElement !== ay) ay.value = state.agent.y.toFixed(3);
}

for (const [id, key] of [["#agent-x", "x"], ["#agent-y", "y"]]) {
  $(id).addEventListener("change", (e) => {
    const v = Number(e.target.value);
    if (!Number.isFinite(v) || v < 0 || v > 1) {
      toast(`Agent ${key} must be a number between 0 and 1, got “${e.target.value}”.`, "error");
      renderAgent();
      return;
    }
    edit((s) => {
      s.agent[key] = v;
    });
  });
}

$("#class-search").addEventListener("input", renderClassPicker);
$("#class-search").addEventListener("keydown", (e) => {
  if (e.key === "Enter") {
    e.preventDefault();
    const first = $("#class-list button");
    if (first) setClass(selected, first.dataset.class);
    e.target.value = "";
    renderClassPicker();
    $("#stage-focus").focus();
  } else if (e.key === "Escape") {
    e.target.value = "";
    renderClassPicker();
    $("#stage-focus").focus();
  }
});

$("#undo").addEventListener("click", undo);
$("#redo").addEventListener("click", redo);
for (const b of document.querySelectorAll("button[data-mode]")) {
  b.addEventListener("click", () => {
    mode = b.dataset.mode;
    render();
  });
}

// ---- keyboard ------------------------------------------------------------------------------

document.addEventListener("keydown", (e) => {
  if (typingIn(e)) return;
  const mod = e.ctrlKey || e.metaKey;
  const step = e.shiftKey ? 0.02 : 0.002;
  if (mod && e.key.toLowerCase() === "z") {
    e.preventDefault();
    if (e.shiftKey) redo();
    else undo();
  } else if (mod && e.key.toLowerCase() === "y") {
    e.preventDefault();
    redo();
  } else if (mod && e.key.toLowerCase() === "s") {
    e.preventDefault();
    autosave.flush();
  } else if (mod || e.altKey && !e.key.startsWith("Arrow")) {
    return;
  } else if (/^[1-9]$/.test(e.key)) {
    const cls = classes[Number(e.key) - 1];
    if (cls) setClass(selected, cls);
  } else if (e.key === "Delete" || e.key === "Backspace") {
    e.preventDefault();
    deleteSelected();
  } else if (e.key.startsWith("Arrow") && selected >= 0) {
    e.preventDefault();
    const dx = e.key === "ArrowLeft" ? -step : e.key === "ArrowRight" ? step : 0;
    const dy = e.key === "ArrowUp" ? -step : e.key === "ArrowDown" ? step : 0;
    nudge(dx, dy, e.altKey);
  } else if (e.key === "]" || e.key === "[") {
    if (!state.objects.length) return;
    const n = state.objects.length;
    select(((selected < 0 ? -1 : selected) + (e.key === "]" ? 1 : n - 1)) % n);
  } else if (e.key === "Escape") {
    mode = "select";
    select(-1);
  } else if (e.key === "/" || e.key === "f") {
    e.preventDefault();
    $("#class-search").focus();
  } else if (e.key === "n") {
    addBoxByKeyboard();
  } else if (e.key === "b") {
    mode = mode === "draw" ? "select" : "draw";
    render();
  } else if (e.key === "g") {
    mode = mode === "agent" ? "select" : "agent";
    render();
  } else if (e.key === "v") {
    mode = "select";
    render();
  } else if (e.key === "PageDown" || e.key === "PageUp") {
    // The next / previous scene, once this one is saved.
    const link = document.querySelector(e.key === "PageDown" ? 'a[rel="next"]' : 'a[rel="prev"]');
    if (!link) return;
    e.preventDefault();
    goWhenSaved(link.href);
  }
});

render();
