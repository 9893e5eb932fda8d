// The 3D viewer of one clip (three.js): the ground-truth and the predicted skeleton, side
// by side or overlaid, the three trackers (head, hands: the network's input) drawn as
// boxes with each skeleton, contacts on the feet (the foot and toe joints turn red and a
// disc lies under the foot; for the prediction the disc's opacity is the probability).
// Positions are world metres, Y up, as the report's data.
import {
  AmbientLight,
  BoxGeometry,
  CircleGeometry,
  Color,
  CylinderGeometry,
  DirectionalLight,
  GridHelper,
  Group,
  HemisphereLight,
  InstancedMesh,
  Matrix4,
  Mesh,
  MeshBasicMaterial,
  MeshLambertMaterial,
  PerspectiveCamera,
  Quaternion,
  Scene,
  SphereGeometry,
  Vector3,
  WebGLRenderer,
} from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

export const COLORS = { gt: '#3d6fb6', pred: '#e8743b', tracker: '#2e9e44', contact: '#d62728', background: '#f6f7f9' };
const SIDE_OFFSET = 1.0; // m along +x for the prediction when side by side

const UP = new Vector3(0, 1, 0);

// One skeleton: joints (spheres), bones (cylinders), trackers (boxes), contact discs.
class Skeleton {
  constructor(scene, clip, color, withTrackers) {
    this.clip = clip;
    this.group = new Group();
    scene.add(this.group);
    const J = clip.segments.length;
    this.color = new Color(color);
    this.contactColor = new Color(COLORS.contact);
    const mat = new MeshLambertMaterial({ color: 0xffffff });
    this.joints = new InstancedMesh(new SphereGeometry(0.028, 16, 12), mat, J);
    this.bones = new InstancedMesh(new CylinderGeometry(0.016, 0.016, 1, 10), new MeshLambertMaterial({ color }), J);
    for (let j = 0; j < J; ++j) this.joints.setColorAt(j, this.color);
    // The instances move every frame: a bounding sphere from one frame would cull them.
    this.joints.frustumCulled = this.bones.frustumCulled = false;
    this.group.add(this.joints, this.bones);
    this.feet = [
      [clip.segments.indexOf('LeftFoot'), clip.segments.indexOf('LeftToe')],
      [clip.segments.indexOf('RightFoot'), clip.segments.indexOf('RightToe')],
    ];
    this.discs = this.feet.map(() => {
      const m = new Mesh(
        new CircleGeometry(0.09, 32),
        new MeshBasicMaterial({ color: COLORS.contact, transparent: true, opacity: 0.7, depthWrite: false }),
      );
      m.rotation.x = -Math.PI / 2;
      m.visible = false;
      this.group.add(m);
      return m;
    });
    this.trackers = [];
    if (withTrackers) {
      const tmat = new MeshLambertMaterial({ color: COLORS.tracker });
      for (let k = 0; k < 3; ++k) {
        const b = new Mesh(new BoxGeometry(k === 0 ? 0.16 : 0.07, k === 0 ? 0.09 : 0.04, k === 0 ? 0.11 : 0.11), tmat);
        this.group.add(b);
        this.trackers.push(b);
      }
    }
    this.world = new Float32Array(J * 3); // what is drawn, for tests
  }

  // pos: Float32Array-like of J * 3 at `at`; contact: [left, right] in [0, 1] or null.
  update(pos, at, contact, trackerPose, tat) {
    const J = this.clip.segments.length;
    const parents = this.clip.parents;
    const m = new Matrix4();
    const q = new Quaternion();
    const p = new Vector3();
    const a = new Vector3();
    const b = new Vector3();
    const s = new Vector3();
    const off = this.group.position;
    for (let j = 0; j < J; ++j) {
      p.set(pos[at + 3 * j], pos[at + 3 * j + 1], pos[at + 3 * j + 2]);
      this.world[3 * j] = p.x + off.x;
      this.world[3 * j + 1] = p.y + off.y;
      this.world[3 * j + 2] = p.z + off.z;
      m.makeTranslation(p.x, p.y, p.z);
      this.joints.setMatrixAt(j, m);
      const par = parents[j];
      if (par < 0) {
        m.makeScale(0, 0, 0);
        this.bones.setMatrixAt(j, m);
        continue;
      }
      a.set(pos[at + 3 * par], pos[at + 3 * par + 1], pos[at + 3 * par + 2]);
      b.copy(p).sub(a);
      const len = b.length();
      q.setFromUnitVectors(UP, len > 1e-9 ? b.clone().divideScalar(len) : UP);
      s.set(1, len, 1);
      m.compose(a.add(b.multiplyScalar(0.5)), q, s);
      this.bones.setMatrixAt(j, m);
    }
    for (let f = 0; f < 2; ++f) {
      const c = contact ? contact[f] : null;
      const on = c !== null && c > 0.5;
      for (const j of this.feet[f]) this.joints.setColorAt(j, on ? this.contactColor : this.color);
      const d = this.discs[f];
      d.visible = on;
      if (on) {
        const j = this.feet[f][0];
        d.position.set(pos[at + 3 * j], 0.003, pos[at + 3 * j + 2]);
        d.material.opacity = 0.25 + 0.6 * c;
      }
    }
    this.joints.instanceMatrix.needsUpdate = true;
    this.joints.instanceColor.needsUpdate = true;
    this.bones.instanceMatrix.needsUpdate = true;
    for (let k = 0; k < this.trackers.length; ++k) {
      const o = tat + 7 * k;
      this.trackers[k].position.set(trackerPose[o], trackerPose[o + 1], trackerPose[o + 2]);
      this.trackers[k].quaternion.set(trackerPose[o + 4], trackerPose[o + 5], trackerPose[o + 6], trackerPose[o + 3]);
    }
  }
}

export class Viewer {
  // container: an element with a size; clip: the report's clip data; onFrame(frame) is
  // called whenever the shown frame changes.
  constructor(container, clip, onFrame) {
    this.clip = clip;
    this.onFrame = onFrame || (() => {});
    this.frames = clip.frames;
    this.J = clip.segments.length;
    this.frame = -1;
    this.playing = false;
    this.speed = 1;
    this.overlay = false;
    this.follow = true;
    this.gt = Float32Array.from(clip.gt, (v) => (v === null ? NaN : v));
    this.pred = Float32Array.from(clip.pred, (v) => (v === null ? NaN : v));
    this.trackerPose = Float32Array.from(clip.tracker_pose);

    this.renderer = new WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(Math.min(2, window.devicePixelRatio || 1));
    this.renderer.setClearColor(new Color(COLORS.background), 1);
    container.appendChild(this.renderer.domElement);
    this.canvas = this.renderer.domElement;

    this.scene = new Scene();
    this.scene.add(new HemisphereLight(0xffffff, 0x8a8f99, 2.2));
    this.scene.add(new AmbientLight(0xffffff, 0.4));
    const sun = new DirectionalLight(0xffffff, 1.6);
    sun.position.set(3, 6, 4);
    this.scene.add(sun);
    const grid = new GridHelper(40, 80, 0xb9c0ca, 0xdde1e7);
    this.scene.add(grid);

    this.gtSkel = new Skeleton(this.scene, clip, COLORS.gt, true);
    this.predSkel = new Skeleton(this.scene, clip, COLORS.pred, true);
    this.setOverlay(false);

    const p0 = this.pelvis(0);
    this.camera = new PerspectiveCamera(40, 1, 0.05, 200);
    this.camera.position.set(p0.x + 1.1, 1.55, p0.z + 3.3);
    this.controls = new OrbitControls(this.camera, this.canvas);
    this.controls.target.set(p0.x + SIDE_OFFSET / 2, 0.95, p0.z);
    this.controls.addEventListener('change', () => this.render());
    this.resize(container);
    new ResizeObserver(() => this.resize(container)).observe(container);
    this.setFrame(Math.min(clip.first_predicted, this.frames - 1));
  }

  pelvis(f) {
    const o = f * this.J * 3;
    return new Vector3(this.gt[o], this.gt[o + 1], this.gt[o + 2]);
  }

  resize(container) {
    const w = Math.max(1, container.clientWidth), h = Math.max(1, container.clientHeight);
    this.renderer.setSize(w, h);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.render();
  }

  setOverlay(on) {
    this.overlay = on;
    this.predSkel.group.position.set(on ? 0 : SIDE_OFFSET, 0, 0);
    // Overlaid, the trackers are drawn once (with the ground truth).
    for (const t of this.predSkel.trackers) t.visible = !on;
    if (this.frame >= 0) this.setFrame(this.frame, true);
  }

  hasPrediction(f) {
    return f >= this.clip.first_predicted && !Number.isNaN(this.pred[f * this.J * 3]);
  }

  setFrame(f, force) {
    f = Math.max(0, Math.min(this.frames - 1, Math.round(f)));
    if (f === this.frame && !force) return;
    const prev = this.frame;
    this.frame = f;
    const at = f * this.J * 3, tat = f * 21;
    const cg = this.clip.contact_gt, cp = this.clip.contact_pred;
    this.gtSkel.update(this.gt, at, [cg[2 * f], cg[2 * f + 1]], this.trackerPose, tat);
    const has = this.hasPrediction(f);
    this.predSkel.group.visible = has;
    if (has) this.predSkel.update(this.pred, at, cp[2 * f] === null ? null : [cp[2 * f], cp[2 * f + 1]], this.trackerPose, tat);
    if (this.follow && prev >= 0) {
      const d = this.pelvis(f).sub(this.pelvis(prev));
      d.y = 0;
      this.camera.position.add(d);
      this.controls.target.add(d);
      this.controls.update();
    }
    this.render();
    this.onFrame(f);
  }

  // World position (what is drawn) of joint j of 'gt' or 'pred'; null when not drawn.
  jointWorld(which, j) {
    const s = which === 'gt' ? this.gtSkel : this.predSkel;
    if (!s.group.visible) return null;
    return [s.world[3 * j], s.world[3 * j + 1], s.world[3 * j + 2]];
  }

  play() {
    if (this.playing) return;
    if (this.frame >= this.frames - 1) this.setFrame(0);
    this.playing = true;
    const t0 = performance.now(), f0 = this.frame;
    const tick = (now) => {
      if (!this.playing) return;
      const f = f0 + Math.floor(((now - t0) / 1000) * this.clip.fps * this.speed);
      if (f >= this.frames - 1) {
        this.setFrame(this.frames - 1);
        this.pause();
        return;
      }
      this.setFrame(f);
      requestAnimationFrame(tick);
    };
    requestAnimationFrame(tick);
  }

  pause() {
    this.playing = false;
    this.onFrame(this.frame);
  }

  render() {
    if (this.camera) this.renderer.render(this.scene, this.camera);
  }
}
