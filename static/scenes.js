// The scenes list: bulk upload of several images at once, one request per file, with each
// file's outcome (its new scene, or the server's reason for refusing it) listed.

import { scenes } from "./endpoints.js";
import { $, el, replace } from "./ui.js";

const panel = $("#upload-panel");
const opener = $("#upload-open");
const input = $("#upload-files");
const results = $("#upload-results");
const dropzone = $("#dropzone");
let queued = [];

opener.addEventListener("click", () => {
  panel.hidden = !panel.hidden;
  opener.setAttribute("aria-expanded", String(!panel.hidden));
  if (!panel.hidden) input.focus();
});

function listQueued() {
  replace(
    results,
    queued.map((f) => el("li", { class: "upload-row", "data-file": f.name }, el("span", { class: "file-name" }, f.name), el("span", { class: "upload-state muted" }, "ready"))),
  );
}

input.addEventListener("change", () => {
  queued = Array.from(input.files || []);
  listQueued();
});

for (const ev of ["dragenter", "dragover"]) {
  dropzone.addEventListener(ev, (e) => {
    e.preventDefault();
    dropzone.classList.add("dragging");
  });
}
for (const ev of ["dragleave", "drop"]) {
  dropzone.addEventListener(ev, () => dropzone.classList.remove("dragging"));
}
dropzone.addEventListener("drop", (e) => {
  e.preventDefault();
  queued = Array.from(e.dataTransfer?.files || []);
  listQueued();
});

$("#upload-form").addEventListener("submit", async (e) => {
  e.preventDefault();
  if (!queued.length) {
    replace(results, el("li", { class: "upload-row error" }, "Choose one or more image files first."));
    return;
  }
  const split = $("#upload-split").value;
  const button = $("#upload-start");
  button.disabled = true;
  let ok = 0;
  const rows = Array.from(results.children);
  for (const [i, file] of queued.entries()) {
    const row = rows[i];
    const stateCell = row.querySelector(".upload-state");
    stateCell.textContent = "uploading…";
    try {
      const scene = await scenes.upload(file, { split });
      ok += 1;
      row.classList.add("ok");
      replace(stateCell, el("a", { href: `/scenes/${scene.id}` }, `scene #${scene.id} — label it →`));
    } catch (err) {
      row.classList.add("error");
      stateCell.textContent = err.message;
    }
  }
  button.disabled = false;
  const failed = queued.length - ok;
  results.append(
    el(
      "li",
      { class: "upload-summary" },
      `${ok} uploaded${failed ? `, ${failed} refused` : ""}. `,
      ok ? el("a", { href: location.pathname + location.search }, "Refresh the list") : null,
    ),
  );
  queued = [];
  input.value = "";
});
