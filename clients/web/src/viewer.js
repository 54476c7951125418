// The 3D view: scene mesh, floor, goal / start markers, Stage-1 key-joint paths and the
// animated character (motion.glb: a skinned mesh whose bones are named as our joints).
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { authHeaders } from "./api.js";

const loader = () => new GLTFLoader().setRequestHeader(authHeaders());

// Same palette as models/gltf.py JOINT_COLORS.
export const JOINT_COLORS = {
  pelvis: 0xf2bf1a,
  right_wrist: 0xe6333f,
  left_wrist: 0x3373f2,
  right_foot: 0xf28019,
  left_foot: 0x26b373,
};
export const jointColor = (name) => JOINT_COLORS[name] ?? 0x9a4dcc;

const SKY = 0xe9eef4;

export class Viewer {
  constructor(canvas) {
    this.canvas = canvas;
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
    this.renderer.shadowMap.enabled = true;
    this.renderer.shadowMap.type = THREE.PCFShadowMap;
    this.renderer.localClippingEnabled = true;
    this.renderer.outputColorSpace = THREE.SRGBColorSpace;
    this.renderer.toneMapping = THREE.ACESFilmicToneMapping;
    this.renderer.toneMappingExposure = 1.05;

    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(SKY);
    this.camera = new THREE.PerspectiveCamera(45, 1, 0.02, 500);
    this.camera.position.set(3.5, 2.6, 4.5);

    const hemi = new THREE.HemisphereLight(0xffffff, 0x8a8478, 2.0);
    this.scene.add(hemi);
    this.sun = new THREE.DirectionalLight(0xffffff, 2.4);
    this.sun.position.set(4, 8, 5);
    this.sun.castShadow = true;
    this.sun.shadow.mapSize.set(2048, 2048);
    this.sun.shadow.bias = -0.0005;
    this.sun.shadow.normalBias = 0.02;
    this.scene.add(this.sun, this.sun.target);

    this.sceneGroup = new THREE.Group();
    this.floorGroup = new THREE.Group();
    this.markerGroup = new THREE.Group();
    this.previewGroup = new THREE.Group();
    this.characterGroup = new THREE.Group();
    this.scene.add(this.sceneGroup, this.floorGroup, this.markerGroup, this.previewGroup, this.characterGroup);

    this.floorY = 0;
    this.floorPlane = new THREE.Plane(new THREE.Vector3(0, 1, 0), 0);
    this.raycaster = new THREE.Raycaster();
    this.timer = new THREE.Timer();
    this.cutPlane = new THREE.Plane(new THREE.Vector3(0, -1, 0), Infinity); // keeps y <= cut
    this.mixer = null;
    this.action = null;
    this.character = null;
    this.bones = {};
    this.playing = false;
    this.onFrame = null; // (time, duration) after each rendered frame while a motion is loaded
    this.onFirstCharacterFrame = null;
    this._firstFramePending = false;
    this._buildFloor(10, 0);

    this.resize();
    window.addEventListener("resize", () => this.resize());
  }

  /** Create the orbit controls (after the app's own pointer listeners, which run first). */
  enableControls() {
    this.controls = new OrbitControls(this.camera, this.canvas);
    this.controls.enableDamping = true;
    this.controls.dampingFactor = 0.12;
    this.controls.target.set(0, 0.9, 0);
    this.controls.addEventListener("change", () => this.invalidate());
    this.controls.update();
    this._dirty = true;
    this.renderer.setAnimationLoop(() => this._tick());
  }

  resize() {
    const rect = this.canvas.parentElement.getBoundingClientRect();
    const w = Math.max(1, rect.width);
    const h = Math.max(1, rect.height);
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.invalidate();
  }

  /** Ask for a redraw (the view renders on demand: while playing, moving, or after a change). */
  invalidate() {
    this._dirty = true;
  }

  _tick() {
    this.timer.update();
    const dt = Math.min(this.timer.getDelta(), 0.1);
    let dirty = this._dirty;
    if (this.mixer && this.playing) {
      this.mixer.update(dt);
      dirty = true;
    }
    if (this.controls?.update()) dirty = true; // moved (or still damping)
    if (!dirty) return;
    this._dirty = false;
    this.renderer.render(this.scene, this.camera);
    if (this.action) {
      this.onFrame?.(this.action.time, this.duration());
      if (this._firstFramePending) {
        this._firstFramePending = false;
        this.onFirstCharacterFrame?.();
      }
    }
  }

  _buildFloor(size, y) {
    this.floorGroup.clear();
    const ground = new THREE.Mesh(
      new THREE.PlaneGeometry(size * 4, size * 4),
      new THREE.ShadowMaterial({ color: 0x1c2733, opacity: 0.22 }),
    );
    ground.rotation.x = -Math.PI / 2;
    ground.position.y = y + 0.001;
    ground.receiveShadow = true;
    ground.name = "floor_shadow";
    const divisions = Math.max(10, Math.min(200, Math.round(size * 2)));
    const grid = new THREE.GridHelper(size * 2, divisions, 0x9aa6b2, 0xc8d0d8);
    grid.position.y = y + 0.002;
    grid.material.transparent = true;
    grid.material.opacity = 0.7;
    this.floorGroup.add(ground, grid);
  }

  /** Show a scene mesh (a GLB from the service) with its floor at `floorY`. */
  async setScene(url, floorY = null) {
    const gltf = await loader().loadAsync(url);
    this.sceneGroup.clear();
    const root = gltf.scene;
    root.traverse((o) => {
      if (o.isMesh) {
        o.material = new THREE.MeshStandardMaterial({
          color: 0xcfc8bd,
          roughness: 0.85,
          metalness: 0.0,
          side: THREE.DoubleSide,
          flatShading: !o.geometry.attributes.normal,
          clippingPlanes: [this.cutPlane],
          clipShadows: true,
        });
        o.castShadow = true;
        o.receiveShadow = true;
      }
    });
    this.sceneGroup.add(root);
    const box = new THREE.Box3().setFromObject(root);
    this.sceneBox = box;
    this.setFloor(floorY ?? (Number.isFinite(box.min.y) ? box.min.y : 0));
    this._fitShadow(box);
    this.frame(box);
    return box;
  }

  /** Cut the scene away above height y (Infinity: no cut), to look into rooms. */
  setCut(y) {
    this.cutPlane.constant = y;
    this.invalidate();
  }

  /** Move the floor (grid, shadow catcher, pick plane) to height y. */
  setFloor(y) {
    this.floorY = y;
    this.floorPlane.constant = -y;
    const size = this.sceneBox ? this.sceneBox.getSize(new THREE.Vector3()) : new THREE.Vector3(8, 0, 8);
    this._buildFloor(Math.max(4, Math.ceil(Math.max(size.x, size.z) + 2)), y);
    this.invalidate();
  }

  _fitShadow(box) {
    const c = box.getCenter(new THREE.Vector3());
    const r = Math.max(2.5, box.getSize(new THREE.Vector3()).length() * 0.6);
    const cam = this.sun.shadow.camera;
    cam.left = -r;
    cam.right = r;
    cam.top = r;
    cam.bottom = -r;
    cam.near = 0.1;
    cam.far = r * 4 + 20;
    cam.updateProjectionMatrix();
    this.sun.target.position.copy(c);
    this.sun.position.copy(c).add(new THREE.Vector3(0.45, 1, 0.6).normalize().multiplyScalar(r * 2 + 5));
  }

  /** Point the camera at a box (by default from the front-right, slightly above). */
  frame(box, direction = null, distance = 2.2) {
    const c = box.getCenter(new THREE.Vector3());
    const size = box.getSize(new THREE.Vector3());
    const radius = Math.max(1.2, Math.min(30, 0.5 * size.length()));
    const dir = (direction?.isVector3 ? direction.clone() : new THREE.Vector3(...(direction || [0.75, 0.6, 1.0]))).normalize();
    this.camera.position.copy(c).add(dir.multiplyScalar(radius * distance));
    this.controls?.target.copy(c);
    this.camera.near = Math.max(0.01, radius / 200);
    this.camera.far = radius * 60;
    this.camera.updateProjectionMatrix();
    this.controls?.update();
    this.invalidate();
  }

  /** Frame a motion (joint positions [F][22][3]) and the scene around it, seen from the right
   * of the way from the start to the goal (or of the body's last facing), a little behind. */
  frameMotion(positions, goal = null) {
    const box = new THREE.Box3();
    for (const frame of positions) for (const p of frame) box.expandByPoint(new THREE.Vector3(...p));
    const pad = new THREE.Vector3(0.4, 0.1, 0.4);
    box.min.sub(pad);
    box.max.add(pad);
    if (this.sceneBox && this.sceneBox.getSize(new THREE.Vector3()).length() < 6) box.union(this.sceneBox);
    const up = new THREE.Vector3(0, 1, 0);
    const first = new THREE.Vector3(...positions[0][0]);
    let way = goal ? new THREE.Vector3(...goal).sub(first).setY(0) : new THREE.Vector3();
    if (way.length() < 0.2) {
      const last = positions[positions.length - 1];
      const left = new THREE.Vector3(...last[1]).sub(new THREE.Vector3(...last[2])); // left_hip - right_hip
      way = new THREE.Vector3().crossVectors(left, up).setY(0);
    }
    way.normalize();
    const right = new THREE.Vector3().crossVectors(way, up);
    const dir = right.multiplyScalar(0.9).addScaledVector(way, -0.35).addScaledVector(up, 0.4);
    this.frame(box, dir, 1.75);
  }

  _ndc(clientX, clientY) {
    const rect = this.canvas.getBoundingClientRect();
    return new THREE.Vector2(((clientX - rect.left) / rect.width) * 2 - 1, -((clientY - rect.top) / rect.height) * 2 + 1);
  }

  /** First hit on the scene mesh or the floor under a pointer: {point, normal, floor} or null. */
  pick(clientX, clientY, { floorOnly = false } = {}) {
    this.raycaster.setFromCamera(this._ndc(clientX, clientY), this.camera);
    const floorHit = this.raycaster.ray.intersectPlane(this.floorPlane, new THREE.Vector3());
    if (floorOnly) return floorHit ? { point: floorHit, normal: new THREE.Vector3(0, 1, 0), floor: true } : null;
    const hits = this.raycaster.intersectObject(this.sceneGroup, true);
    const hit = hits.find((h) => h.point.y <= this.cutPlane.constant + 1e-4); // not cut away
    const floorDist = floorHit ? floorHit.distanceTo(this.raycaster.ray.origin) : Infinity;
    if (hit && hit.distance <= floorDist) {
      const normal = hit.face
        ? hit.face.normal.clone().transformDirection(hit.object.matrixWorld)
        : new THREE.Vector3(0, 1, 0);
      if (normal.dot(this.raycaster.ray.direction) > 0) normal.negate(); // the side we look at
      return { point: hit.point.clone(), normal, floor: false };
    }
    return floorHit ? { point: floorHit, normal: new THREE.Vector3(0, 1, 0), floor: true } : null;
  }

  /** The marker (goal sphere / start disc) under a pointer, or null. */
  pickMarker(clientX, clientY) {
    this.raycaster.setFromCamera(this._ndc(clientX, clientY), this.camera);
    const hits = this.raycaster.intersectObjects(this.markerGroup.children, true);
    for (const h of hits) {
      let o = h.object;
      while (o && !o.userData.markerId) o = o.parent;
      if (o) return o.userData.markerId;
    }
    return null;
  }

  /** Screen (client) coordinates of a world point. */
  worldToClient(p) {
    const v = new THREE.Vector3(...p).project(this.camera);
    const rect = this.canvas.getBoundingClientRect();
    return { x: rect.left + ((v.x + 1) / 2) * rect.width, y: rect.top + ((1 - v.y) / 2) * rect.height, visible: v.z < 1 };
  }

  // ---- markers
  setMarkers(goals, start) {
    this.invalidate();
    this.markerGroup.clear();
    goals.forEach((g, i) => {
      const mesh = new THREE.Mesh(
        new THREE.SphereGeometry(0.045, 32, 16),
        new THREE.MeshStandardMaterial({ color: jointColor(g.joint), roughness: 0.35, emissive: jointColor(g.joint), emissiveIntensity: 0.25 }),
      );
      mesh.castShadow = true;
      mesh.position.set(...g.position);
      mesh.userData.markerId = `goal:${i}`;
      mesh.name = `goal_${g.joint}`;
      const halo = new THREE.Mesh(
        new THREE.RingGeometry(0.06, 0.075, 40),
        new THREE.MeshBasicMaterial({ color: jointColor(g.joint), side: THREE.DoubleSide, transparent: true, opacity: 0.8, depthTest: false }),
      );
      halo.renderOrder = 10;
      halo.onBeforeRender = () => halo.quaternion.copy(this.camera.quaternion);
      mesh.add(halo);
      this.markerGroup.add(mesh);
    });
    if (start) {
      const group = new THREE.Group();
      group.userData.markerId = "start";
      group.name = "start";
      const disc = new THREE.Mesh(
        new THREE.CircleGeometry(0.22, 48),
        new THREE.MeshBasicMaterial({ color: 0x2a7fff, transparent: true, opacity: 0.22, depthWrite: false }),
      );
      disc.rotation.x = -Math.PI / 2;
      const ring = new THREE.Mesh(
        new THREE.RingGeometry(0.2, 0.235, 48),
        new THREE.MeshBasicMaterial({ color: 0x2a7fff, side: THREE.DoubleSide }),
      );
      ring.rotation.x = -Math.PI / 2;
      const arrowShape = new THREE.Shape();
      arrowShape.moveTo(-0.08, 0.1);
      arrowShape.lineTo(0.08, 0.1);
      arrowShape.lineTo(0, 0.38);
      arrowShape.closePath();
      const arrow = new THREE.Mesh(
        new THREE.ShapeGeometry(arrowShape),
        new THREE.MeshBasicMaterial({ color: 0x2a7fff, side: THREE.DoubleSide }),
      );
      arrow.rotation.x = Math.PI / 2; // shape +Y -> world +Z
      group.add(disc, ring, arrow);
      group.position.set(start.position[0], this.floorY + 0.006, start.position[2]);
      group.rotation.y = (start.facing_deg * Math.PI) / 180;
      this.markerGroup.add(group);
    }
  }

  // ---- Stage-1 key-joint paths
  setPreview(keyJoints) {
    this.invalidate();
    this.previewGroup.clear();
    for (const [joint, pts] of Object.entries(keyJoints || {})) {
      if (!pts || pts.length < 2) continue;
      const curve = new THREE.CatmullRomCurve3(pts.map((p) => new THREE.Vector3(...p)));
      const tube = new THREE.Mesh(
        new THREE.TubeGeometry(curve, Math.min(400, pts.length * 2), 0.012, 8, false),
        new THREE.MeshStandardMaterial({ color: jointColor(joint), roughness: 0.5, transparent: true, opacity: 0.85 }),
      );
      tube.name = `keyjoints_${joint}`;
      this.previewGroup.add(tube);
    }
  }

  // ---- the character
  async setMotion(url) {
    const gltf = await loader().loadAsync(url);
    this.clearMotion();
    const root = gltf.scene;
    this.bones = {};
    root.traverse((o) => {
      if (o.name.startsWith("goal_") || o.name.startsWith("keyjoints_") || o.name === "scene_mesh") {
        o.visible = false; // drawn by the app itself
      }
      if (o.isSkinnedMesh) {
        o.castShadow = true;
        o.frustumCulled = false;
        o.material.roughness = 0.55;
      }
      if (o.isBone) this.bones[o.name] = o;
    });
    this.character = root;
    this.characterGroup.add(root);
    this.mixer = new THREE.AnimationMixer(root);
    this.clip = gltf.animations[0];
    this.action = this.mixer.clipAction(this.clip);
    this.action.setLoop(THREE.LoopRepeat, Infinity);
    this.action.play();
    this.mixer.update(0);
    this.playing = true;
    this._firstFramePending = true;
    this.invalidate();
    return gltf;
  }

  clearMotion() {
    this.invalidate();
    this.characterGroup.clear();
    this.character = null;
    this.mixer = null;
    this.action = null;
    this.bones = {};
  }

  duration() {
    return this.clip ? this.clip.duration : 0;
  }

  setTime(t) {
    if (!this.action) return;
    this.action.time = Math.max(0, Math.min(t, this.duration()));
    this.mixer.update(0);
    this.character.updateMatrixWorld(true);
    this.invalidate();
  }

  jointWorldPosition(name) {
    const bone = this.bones[name];
    if (!bone) return null;
    this.character.updateMatrixWorld(true);
    const v = bone.getWorldPosition(new THREE.Vector3());
    return [v.x, v.y, v.z];
  }
}
