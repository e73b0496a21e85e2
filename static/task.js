// One task (/tasks/{name}): its AOG drawn in full; clicking branch numbers explores a parse
// and lists the plan it yields (nothing is saved here).

import { drawAog, layout, normalizeAog, walk } from "./aog.js";
import { $, el, pageData, replace } from "./ui.js";

const { task } = pageData();
const aog = normalizeAog(task.aog);
const lay = layout(aog);
let choices = [];

function choose(orNode, branch) {
  const w = walk(aog, choices);
  if (orNode === w.next) choices.push(branch);
  else {
    const k = w.orNodes.indexOf(orNode);
    if (k < 0) return;
    choices = [...choices.slice(0, k), branch];
  }
  render();
}

function render() {
  const w = walk(aog, choices);
  drawAog($("#aog"), aog, { choices, walk: w, layout: lay, onChoose: choose });
  const steps = w.plan.map((i) => aog.nodes[i].atomic);
  replace(
    $("#plan-list"),
    steps.map((s, i) => el("li", { class: "plan-step" }, el("span", { class: "step-no" }, String(i + 1)), el("code", {}, `${s.action}(${s.object})`))),
    w.next !== null ? el("li", { class: "plan-step pending-step" }, el("span", { class: "step-no" }, "…"), `choose at ${aog.nodes[w.next].label}`) : null,
  );
}

$("#reset-parse").addEventListener("click", () => {
  choices = [];
  render();
});
document.addEventListener("keydown", (e) => {
  if (e.key === "Backspace" && choices.length && !(e.target instanceof HTMLInputElement)) {
    e.preventDefault();
    choices.pop();
    render();
  }
});
render();
