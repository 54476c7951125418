// Unit tests of the web client's API helpers (node --test; no browser needed).
import assert from "node:assert/strict";
import { test } from "node:test";
import { ApiError, errorTargets } from "../src/api.js";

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
