// The vocabulary page (/vocabulary): the vocabulary as JSON, saved by PUT
// /api/domain/vocabulary (it may grow; removing what stored data uses is refused with a
// message saying how many use it).

import { put } from "./api.js";
import { $, pageData } from "./ui.js";

const { vocabulary } = pageData();
const box = $("#vocabulary-json");
box.value = JSON.stringify(vocabulary, null, 2);

$("#save-vocabulary").addEventListener("click", async () => {
  const out = $("#vocabulary-result");
  let body;
  try {
    body = JSON.parse(box.value);
  } catch (e) {
    out.textContent = `not JSON: ${e.message}`;
    return;
  }
  try {
    await put("/api/domain/vocabulary", body);
    out.textContent = "Saved. The models must be retrained (run the pipeline).";
    setTimeout(() => window.location.reload(), 800);
  } catch (e) {
    out.textContent = e.message;
  }
});
