// The viewer alone (gallery.html): the scene and one motion from the URL, the goal as a sphere,
// a fixed camera; window.__gallery lets a headless browser step through the frames.
import * as THREE from "three";
import { Viewer, jointColor } from "./viewer.js";

const q = new URLSearchParams(location.search);
const vec = (s) => (s ? s.split(",").map(Number) : null);
const viewer = new Viewer(document.getElementById("view"));
window.__gallery = { ready: false, error: null };

async function main() {
  if (q.get("scene")) await viewer.setScene(q.get("scene"), q.has("floor") ? Number(q.get("floor")) : null);
  await viewer.setMotion(q.get("motion"));
  viewer.playing = false;
  const goal = vec(q.get("goal"));
  if (goal) {
    const ball = new THREE.Mesh(
      new THREE.SphereGeometry(0.05, 24, 16),
      new THREE.MeshStandardMaterial({ color: jointColor("right_wrist"), emissive: 0x330000 }),
    );
    ball.position.set(...goal);
    viewer.markerGroup.add(ball);
  }
  const c = vec(q.get("center")) || [0, 1, 0];
  const r = Number(q.get("radius") || 2);
  const box = { getCenter: (v) => v.set(...c), getSize: (v) => v.set(r, r, r) };
  viewer.frame(box, vec(q.get("dir")), 2.4);
  viewer.camera.lookAt(...c); // no orbit controls here to aim it
  window.__gallery = {
    ready: true,
    duration: viewer.duration(),
    setTime: (t) => {
      viewer.setTime(t);
      viewer.renderer.render(viewer.scene, viewer.camera);
    },
  };
}
main().catch((e) => (window.__gallery = { ready: false, error: String(e) }));
