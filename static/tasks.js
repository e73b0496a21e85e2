// Tasks (/tasks): a miniature of every task's AOG on its card.

import { drawAog, normalizeAog } from "./aog.js";
import { $$, pageData, svg } from "./ui.js";

const { tasks } = pageData();
for (const box of $$("[data-aog-for]")) {
  const t = tasks[box.dataset.aogFor];
  if (!t) continue;
  const el = svg("svg", { class: "aog-svg aog-svg-mini" });
  box.append(el);
  drawAog(el, normalizeAog(t.aog), { choices: [] });
  // The miniature scales to its card; the full drawing is on the task's page.
  el.removeAttribute("width");
  el.removeAttribute("height");
}
