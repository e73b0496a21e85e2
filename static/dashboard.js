// Dashboard: the teaching loop's card. Follows a running pipeline (stage and progress, polled
// every two seconds; the page reloads when it ends) and starts one ("retrain with my reviews").

import { jobs } from "./endpoints.js";
import { $, toast } from "./ui.js";

const card = $("#loop-card");
const ACTIVE = new Set(["queued", "running"]);

async function follow(id) {
  let job;
  try {
    job = await jobs.get(id);
  } catch {
    setTimeout(() => follow(id), 5000);
    return;
  }
  if (!ACTIVE.has(job.state)) {
    location.reload();
    return;
  }
  const p = job.progress || {};
  const stage = p.stage ? p.stage.replaceAll("_", " ") : job.state;
  $("#loop-stage").textContent = `${stage}${p.total ? ` (${p.step} of ${p.total})` : ""}`;
  const bar = $("#loop-progress");
  if (bar && p.total) {
    bar.max = p.total;
    bar.value = p.step;
  }
  setTimeout(() => follow(id), 2000);
}

if (card) {
  const running = Number(card.dataset.runningJob);
  if (running) follow(running);
  $("#retrain")?.addEventListener("click", async (e) => {
    e.target.disabled = true;
    try {
      const job = await jobs.create("pipeline", {});
      toast(`Retraining with the reviews (job #${job.id}).`, "ok");
      setTimeout(() => location.reload(), 500);
    } catch (err) {
      toast(`Not started: ${err.message}`, "error", 8000);
      e.target.disabled = false;
    }
  });
}
