// The AOG editor (/tasks/new, /tasks/{name}/edit): the text is checked as it is typed by
// POST /api/domain/validate (nothing stored); problems are marked at their line, the graph is
// drawn with the task page's AOG view, the parses counted, and for an edit the page says what
// the new graph does to the task's annotations. Save = POST /api/tasks or PUT /api/tasks/{name}.

import { post, put } from "./api.js";
import { drawAog, normalizeAog } from "./aog.js";
import { $, debounce, el, pageData, replace } from "./ui.js";

const data = pageData();
const text = $("#aog-text");
const gutter = $("#gutter");
const save = $("#save");
let version = data.version;
let checked = null; // the last answer of validate, for the text it was asked about
let pending = null;

text.value = data.text;
if (data.macros?.length) {
  $("#macros-note").textContent = `macros of the other tasks you may use: ${data.macros.join(", ")}`;
}

function taskName() {
  return data.mode === "edit" ? data.name : ($("#task-name")?.value.trim() || "");
}

function drawGutter(badLines) {
  const n = text.value.split("\n").length;
  replace(
    gutter,
    ...Array.from({ length: n }, (_, i) => {
      const line = i + 1;
      return el("span", { class: badLines.has(line) ? "err" : "", "data-line": String(line) }, `${line}\n`);
    }),
  );
  gutter.scrollTop = text.scrollTop;
}

function show(answer) {
  const problems = answer.problems || [];
  drawGutter(new Set(problems.map((p) => p.line).filter(Boolean)));
  replace(
    $("#problems"),
    ...problems.map((p) =>
      el("li", { "data-line": String(p.line) }, p.line ? `line ${p.line}, column ${p.column}: ${p.message}` : p.message),
    ),
  );
  const parses = $("#parses");
  parses.dataset.parses = answer.valid ? String(answer.parses) : "";
  parses.textContent = answer.valid ? `${answer.parses} parses` : "";
  if (answer.valid) drawAog($("#aog"), normalizeAog(answer.aog), { choices: [] });
  const carry = $("#carry");
  if (answer.valid && answer.annotations) {
    const a = answer.annotations;
    carry.textContent =
      `Saving: the ${a.annotations} annotations stay on version ${version}; ` +
      `${a.carried_over} are carried over (the new graph still yields their plan), ` +
      `${a.not_carried_over} would not be. The models must be retrained (run the pipeline).`;
  } else if (answer.valid) {
    carry.textContent = "Saving adds the task; the models must be retrained to plan it (run the pipeline).";
  } else carry.textContent = "";
  save.disabled = !answer.valid || (data.mode === "new" && !taskName());
}

async function check() {
  if (pending) pending.abort();
  pending = new AbortController();
  const body = { aog: text.value };
  if (data.mode === "edit") body.task = data.name;
  try {
    checked = await post("/api/domain/validate", body, { signal: pending.signal, quiet: true });
    show(checked);
  } catch (e) {
    if (e.name === "AbortError") return;
    show({ valid: false, problems: [{ line: 0, column: 0, message: e.message }] });
  }
}

const checkSoon = debounce(check, 250);
text.addEventListener("input", () => {
  drawGutter(new Set());
  save.disabled = true;
  checkSoon();
});
text.addEventListener("scroll", () => (gutter.scrollTop = text.scrollTop));
$("#task-name")?.addEventListener("input", () => {
  save.disabled = !(checked?.valid && taskName());
});

save.addEventListener("click", async () => {
  const title = $("#task-title").value.trim() || taskName().replaceAll("_", " ");
  const seen = $("#task-seen").checked;
  const out = $("#save-result");
  save.disabled = true;
  try {
    const saved =
      data.mode === "edit"
        ? await put(`/api/tasks/${encodeURIComponent(data.name)}`, { version, aog: text.value, title, seen })
        : await post("/api/tasks", { name: taskName(), title, seen, aog: text.value });
    version = saved.version;
    replace(out, `Saved: ${saved.name} version ${saved.version}. ${saved.message} `, el("a", { href: `/tasks/${saved.name}` }, "Open the task"));
    out.dataset.saved = saved.name;
  } catch (e) {
    out.textContent = e.message;
    save.disabled = false;
  }
});

drawGutter(new Set());
check();
