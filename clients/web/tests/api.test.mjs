// Unit tests of the web client's API helpers (node --test; no browser needed).
import assert from "node:assert/strict";
import { test } from "node:test";
import { ApiError, errorTargets, progressFraction, sseParser, taskCatalog } from "../src/api.js";

const err = (problem) => new ApiError(422, problem);

test("a problem's field names the form element that shows it", () => {
  assert.deepEqual(errorTargets(err({ detail: "x", field: "goals[1].position" })), ["goals.1"]);
  assert.deepEqual(errorTargets(err({ detail: "x", field: "start.position" })), ["start"]);
  assert.deepEqual(errorTargets(err({ detail: "x", field: "scene_id" })), ["scene"]);
  assert.deepEqual(errorTargets(err({ detail: "x", field: "file" })), ["scene"]);
  assert.deepEqual(errorTargets(err({ detail: "x", field: "task" })), ["task"]);
  assert.deepEqual(errorTargets(err({ detail: "x", field: "body.segment_scales.thigh" })), ["body"]);
  assert.deepEqual(errorTargets(err({ detail: "x" })), ["general"]);
});

test("request-validation errors (FastAPI loc arrays) map the same way", () => {
  const e = err({
    detail: "2 fields",
    errors: [
      { loc: ["body", "frames"], msg: "too big", type: "less_than_equal" },
      { loc: ["body", "body", "height_m"], msg: "too tall", type: "less_than_equal" },
      { loc: ["body", "goals", 0, "position"], msg: "3 numbers", type: "too_short" },
      { loc: ["body", "samples"], msg: "x", type: "x" },
    ],
  });
  assert.deepEqual(errorTargets(e), ["frames", "body", "goals.0", "samples"]);
});

test("ApiError carries the problem's words", () => {
  const e = err({ detail: "goals[0]: the goal is 9.1 m from the start", code: "too_far", field: "goals[0].position" });
  assert.equal(e.message, "goals[0]: the goal is 9.1 m from the start");
  assert.equal(e.code, "too_far");
  assert.equal(e.status, 422);
});

test("the task catalog (GET /v1/tasks) gives each task's goal joints, every key joint and the spans", () => {
  const c = taskCatalog({
    tasks: [
      { name: "reach", key_joints: ["pelvis", "right_wrist"], goal_joints: ["right_wrist"], summary: "x" },
      { name: "sit", key_joints: ["pelvis", "left_wrist", "right_wrist"], goal_joints: ["pelvis", "left_wrist"], summary: "y" },
    ],
    stage_spans: { stage1: [0, 0.35], stage2: [0.35, 0.95], metrics: [0.95, 1] },
  });
  assert.deepEqual(c.goals, { reach: ["right_wrist"], sit: ["pelvis", "left_wrist"] });
  assert.deepEqual(c.joints, ["pelvis", "right_wrist", "left_wrist"]);
  assert.deepEqual(c.spans.stage2, [0.35, 0.95]);
  const empty = taskCatalog(null);
  assert.deepEqual([empty.tasks, empty.goals, empty.joints, empty.spans], [[], {}, [], {}]);
});

test("a progress fraction is the event's own, else the step placed in its stage's span", () => {
  const spans = { stage1: [0, 0.35], stage2: [0.35, 0.95] };
  assert.equal(progressFraction({ stage: "stage2", step: 1, total: 4, fraction: 0.5 }, spans), 0.5);
  assert.equal(progressFraction({ stage: "stage2", step: 3, total: 4 }, spans), 0.35 + 0.6 * 0.75);
  assert.equal(progressFraction({ stage: "stage1", step: 0, total: 10 }, spans), 0);
  assert.equal(progressFraction({ stage: "validate", step: 1, total: 2 }, spans), null);
  assert.equal(progressFraction({ status: "queued" }, spans), null);
});

test("the event-stream parser gives events split anywhere across chunks", () => {
  const got = [];
  const p = sseParser((type, data, id) => got.push([type, data, id]));
  const text =
    ': heartbeat\n\nevent: progress\nid: 1-0\ndata: {"step": 1}\n\n' +
    'event: succeeded\r\nid: 2-0\r\ndata: {"a":\r\ndata: 2}\r\n\r\ndata: plain\n\n';
  for (let i = 0; i < text.length; i += 7) p.push(text.slice(i, i + 7));
  assert.deepEqual(got, [
    ["progress", '{"step": 1}', "1-0"],
    ["succeeded", '{"a":\n2}', "2-0"],
    ["message", "plain", "2-0"],
  ]);
});
