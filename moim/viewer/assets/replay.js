/* moim replay: the robot of a rollout, its reference as a ghost and the person's arm, drawn
 * with three.js (the global THREE of three.min.js) from a "moim.replay" JSON block
 * (schema: moim/viewer/scene.py). No network, no modules: it runs from a plain file.
 *
 * Markup: a div of class "moim-replay" whose data-replay attribute names the id of a
 * script element of type application/json holding the data. The first replay of a page is
 * window.moimReplay (state(), robotScreenBox(), setTime(), select() for tests and scripts).
 */
(function () {
  "use strict";
  const T = window.THREE;
  const DTYPES = { f4: Float32Array, u2: Uint16Array, u4: Uint32Array, i2: Int16Array };
  const SPEEDS = [0.1, 0.25, 0.5, 1, 2, 4, 8, 16, 32];
  const PERSON_COLOR = 0xc2187a;
  const VIEWS = { // camera direction from the target (robot base frame: x forward, z up)
    "3/4": [2.1, -1.6, 0.9],
    front: [1, 0, 0.12],
    side: [0, -1, 0.12],
    top: [0.02, 0, 1],
  };
  const Z = new T.Vector3(0, 0, 1);
  const Y = new T.Vector3(0, 1, 0);

  function decode(arr) {
    let bytes;
    if (Uint8Array.fromBase64) bytes = Uint8Array.fromBase64(arr.b64); // native, ~10x faster
    else {
      const bin = atob(arr.b64);
      bytes = new Uint8Array(bin.length);
      for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    }
    const raw = new DTYPES[arr.dtype](bytes.buffer);
    if (!arr.scale) return raw;
    const out = new Float32Array(raw.length); // quantised: value = int * scale[i % k]
    const k = arr.scale.length;
    for (let i = 0; i < raw.length; i++) out[i] = raw[i] * arr.scale[i % k];
    return out;
  }

  function el(tag, attrs, children) {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (k === "text") e.textContent = v;
      else e.setAttribute(k, v);
    }
    for (const c of children || []) e.appendChild(c);
    return e;
  }

  // is WebGL drawn on the CPU here (headless browsers, VMs without a GPU)?
  function softwareGL() {
    const gl = document.createElement("canvas").getContext("webgl2");
    if (!gl) return false;
    const info = gl.getExtension("WEBGL_debug_renderer_info");
    const name = String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
    const lose = gl.getExtension("WEBGL_lose_context");
    if (lose) lose.loseContext();
    return /swiftshader|llvmpipe|softpipe|software/i.test(name);
  }

  function quat(w, x, y, z) {
    return new T.Quaternion(x, y, z, w); // MuJoCo w x y z -> three x y z w
  }

  class Replay {
    constructor(root, data) {
      this.startMs = performance.now(); // [ms] since navigation: when the script began
      this.root = root;
      this.data = data;
      this.arrays = new Map();
      this.clipIndex = 0;
      this.trackIndex = 0;
      this.time = 0;
      this.playing = false;
      this.speed = 1;
      this.dirty = true;
      this.framesDrawn = 0;
      this.drawTimes = [];
      this.firstDrawMs = null;
      this.scrubbing = false;
      this.lastVideoFrame = -1;
      this.waiters = [];
      this.buildDom();
      this.buildScene();
      this.select(0, 0);
      this.setView("3/4");
      this.builtMs = performance.now(); // scene, meshes and first track decoded
      this.lastNow = null;
      requestAnimationFrame((now) => this.loop(now));
    }

    array(id) {
      if (id === null || id === undefined) return null;
      if (!this.arrays.has(id)) this.arrays.set(id, decode(this.data.arrays[id]));
      return this.arrays.get(id);
    }

    get clip() { return this.data.clips[this.clipIndex]; }
    get track() { return this.clip.tracks[this.trackIndex]; }
    get duration() { return Math.max(0, (this.track.n - 1) * this.track.dt_s); }

    // ---- page elements ---------------------------------------------------------------------
    buildDom() {
      const r = this.root;
      r.tabIndex = 0;
      this.clipSelect = el("select", { class: "mr-clip", "aria-label": "reference" });
      this.data.clips.forEach((c, i) => this.clipSelect.appendChild(el("option", { value: i, text: c.name })));
      this.trackSelect = el("select", { class: "mr-track", "aria-label": "controller" });
      const legend = el("span", { class: "mr-legend" }, [
        el("span", { class: "mr-key mr-key-robot", text: "robot" }),
        el("span", { class: "mr-key mr-key-ghost", text: "reference (ghost)" }),
        el("span", { class: "mr-key mr-key-person", text: "person" }),
      ]);
      const top = el("div", { class: "mr-top" }, [
        el("label", { text: "reference " }, [this.clipSelect]),
        el("label", { text: "controller " }, [this.trackSelect]),
        legend,
      ]);
      this.canvas = el("canvas", { class: "mr-canvas" });
      this.view = el("div", { class: "mr-view" }, [this.canvas]);
      this.videoImg = el("img", { class: "mr-video-img", alt: "source video frame" });
      this.videoBox = el("div", { class: "mr-video" }, [this.videoImg]);
      const stage = el("div", { class: "mr-stage" }, [this.view, this.videoBox]);
      this.playButton = el("button", { class: "mr-play", type: "button", text: "play" });
      this.slider = el("input", { class: "mr-slider", type: "range", min: 0, max: 1, step: "any", value: 0, "aria-label": "time" });
      this.timeLabel = el("span", { class: "mr-time" });
      this.speedSelect = el("select", { class: "mr-speed", "aria-label": "speed" });
      for (const s of SPEEDS) this.speedSelect.appendChild(el("option", { value: s, text: s + "x" }));
      this.speedSelect.value = "1";
      const toggles = ["robot", "ghost", "person", "floor"].map((name) => {
        const box = el("input", { type: "checkbox", class: "mr-show-" + name });
        box.checked = true;
        box.addEventListener("change", () => { this.show(name, box.checked); });
        return el("label", { class: "mr-toggle" }, [box, document.createTextNode(name)]);
      });
      const views = Object.keys(VIEWS).map((v) => {
        const b = el("button", { type: "button", class: "mr-view-" + v.replace("/", "-"), text: v });
        b.addEventListener("click", () => this.setView(v));
        return b;
      });
      const controls = el("div", { class: "mr-controls" }, [
        this.playButton, this.slider, this.timeLabel,
        el("label", { text: "speed " }, [this.speedSelect]),
      ]);
      const options = el("div", { class: "mr-options" }, [
        el("span", { text: "show:" }), ...toggles,
        el("span", { class: "mr-sep", text: "camera:" }), ...views,
        el("span", { class: "mr-hint", text: "drag: orbit, right-drag: pan, wheel: zoom; space: play, arrows: step" }),
      ]);
      r.append(top, stage, controls, options);

      this.clipSelect.addEventListener("change", () => this.select(+this.clipSelect.value, 0));
      this.trackSelect.addEventListener("change", () => this.select(this.clipIndex, +this.trackSelect.value));
      this.playButton.addEventListener("click", () => this.play(!this.playing));
      this.speedSelect.addEventListener("change", () => { this.speed = +this.speedSelect.value; });
      this.slider.addEventListener("pointerdown", () => { this.scrubbing = true; });
      this.slider.addEventListener("pointerup", () => { this.scrubbing = false; });
      this.slider.addEventListener("input", () => this.setTime(+this.slider.value));
      r.addEventListener("keydown", (e) => {
        if (["SELECT", "INPUT", "BUTTON"].includes(e.target.tagName)) return; // their own keys
        if (e.key === " ") { this.play(!this.playing); e.preventDefault(); }
        else if (e.key === "ArrowRight" || e.key === "ArrowLeft") {
          const step = (e.key === "ArrowRight" ? 1 : -1) * this.track.dt_s;
          this.play(false);
          this.setTime(this.time + step);
          e.preventDefault();
        }
      });
    }

    // ---- 3D scene --------------------------------------------------------------------------
    buildScene() {
      const rb = this.data.robot;
      this.software = softwareGL();
      // multisampling costs a CPU renderer (SwiftShader, llvmpipe) more than the rest of a frame
      this.renderer = new T.WebGLRenderer({ canvas: this.canvas, antialias: !this.software });
      this.fullRatio = Math.min(window.devicePixelRatio || 1, 2);
      // drawn on the CPU, a playing replay renders fewer pixels (a paused one all of them)
      this.playRatio = this.software ? 0.7 * this.fullRatio : this.fullRatio;
      this.renderer.setPixelRatio(this.fullRatio);
      this.scene = new T.Scene();
      this.scene.background = new T.Color(0xeef1f5);
      this.camera = new T.PerspectiveCamera(35, 1, 0.01, 100);
      this.camera.up.copy(Z);
      this.scene.add(new T.HemisphereLight(0xffffff, 0x8090a0, 2.2));
      const sun = new T.DirectionalLight(0xffffff, 1.6);
      sun.position.set(2, -3, 4);
      this.scene.add(sun);
      const fill = new T.DirectionalLight(0xffffff, 0.6);
      fill.position.set(-3, 2, 1);
      this.scene.add(fill);
      this.floor = new T.GridHelper(2, 20, 0x8d99a6, 0xc6ced7); // 2 m, 10 cm squares
      this.floor.rotation.x = Math.PI / 2; // GridHelper lies in x-z; the floor is x-y
      this.scene.add(this.floor);

      // the meshes as the page carries them: vertex normals creased on the host
      const meshes = rb.meshes.map((m) => {
        const g = new T.BufferGeometry();
        g.setAttribute("position", new T.BufferAttribute(this.array(m.vert), 3));
        g.setAttribute("normal", new T.BufferAttribute(this.array(m.normal), 3));
        g.setIndex(new T.BufferAttribute(this.array(m.face), 1));
        return g;
      });
      const ghostColor = rb.ghost_rgba;
      const ghostMaterial = new T.MeshLambertMaterial({
        color: new T.Color(ghostColor[0], ghostColor[1], ghostColor[2]),
        transparent: true, opacity: ghostColor[3], depthWrite: false,
        // pushed back in depth: where it lies on the robot (good tracking) the robot shows
        polygonOffset: true, polygonOffsetFactor: 2, polygonOffsetUnits: 8,
      });
      const makeRobot = (ghost) => {
        const bodies = rb.bodies.map(() => new T.Group());
        for (const g of rb.geoms) {
          const geometry = this.geometry(g, meshes);
          const material = ghost ? ghostMaterial : new T.MeshLambertMaterial({
            color: new T.Color(g.rgba[0], g.rgba[1], g.rgba[2]),
            transparent: g.rgba[3] < 1, opacity: g.rgba[3],
          });
          const mesh = new T.Mesh(geometry, material);
          mesh.position.set(g.pos[0], g.pos[1], g.pos[2]);
          mesh.quaternion.copy(quat(...g.quat));
          if (g.type === "ellipsoid") mesh.scale.set(g.size[0], g.size[1], g.size[2]);
          if (ghost) mesh.renderOrder = 1;
          bodies[g.body].add(mesh);
        }
        const group = new T.Group();
        rb.static_pose.forEach((p, b) => {
          if (p) {
            bodies[b].position.set(p[0], p[1], p[2]);
            bodies[b].quaternion.copy(quat(p[3], p[4], p[5], p[6]));
          }
          group.add(bodies[b]);
        });
        this.scene.add(group);
        return { group, moving: bodies.filter((_, b) => rb.moving[b]) };
      };
      this.robot = makeRobot(false);
      this.ghost = makeRobot(true);

      // drawn over the robot (whose arm it overlaps by construction), so it is never hidden
      // (in the transparent pass, after the ghost, which would tint it otherwise)
      const personMaterial = new T.MeshLambertMaterial({ color: PERSON_COLOR, depthTest: false, transparent: true });
      this.person = new T.Group();
      this.joints = [0, 1, 2, 3].map(() => {
        const s = new T.Mesh(new T.SphereGeometry(0.024, 14, 8), personMaterial);
        s.renderOrder = 3;
        this.person.add(s);
        return s;
      });
      const bone = new T.CylinderGeometry(0.011, 0.011, 1, 8, 1, true);
      bone.translate(0, 0.5, 0); // from its base at the origin, along +y
      this.bones = [0, 1, 2].map(() => {
        const c = new T.Mesh(bone, personMaterial);
        c.renderOrder = 2;
        this.person.add(c);
        return c;
      });
      this.scene.add(this.person);

      this.controls = new T.OrbitControls(this.camera, this.canvas);
      this.controls.addEventListener("change", () => { this.dirty = true; });
      new ResizeObserver(() => this.resize()).observe(this.view);
      this.resize();
    }

    geometry(g, meshes) {
      const s = g.size;
      let geo;
      switch (g.type) {
        case "mesh": return meshes[g.mesh];
        case "sphere": return new T.SphereGeometry(s[0], 24, 16);
        case "ellipsoid": return new T.SphereGeometry(1, 24, 16);
        case "box": return new T.BoxGeometry(2 * s[0], 2 * s[1], 2 * s[2]);
        case "capsule": geo = new T.CapsuleGeometry(s[0], 2 * s[1], 6, 16); break;
        case "cylinder": geo = new T.CylinderGeometry(s[0], s[0], 2 * s[1], 24); break;
        default: throw new Error("moim replay: geom type " + g.type);
      }
      geo.rotateX(Math.PI / 2); // three's capsules and cylinders run along y, MuJoCo's along z
      return geo;
    }

    resize() {
      const w = Math.max(1, this.view.clientWidth);
      const h = Math.max(1, this.view.clientHeight);
      this.renderer.setSize(w, h, false);
      this.camera.aspect = w / h;
      this.camera.updateProjectionMatrix();
      this.dirty = true;
    }

    show(name, on) {
      const obj = { robot: this.robot.group, ghost: this.ghost.group, person: this.person, floor: this.floor }[name];
      obj.userData.hidden = !on;
      this.dirty = true;
      this.root.querySelector(".mr-show-" + name).checked = on;
    }

    // ---- selection and time ----------------------------------------------------------------
    select(clip, track) {
      this.clipIndex = clip;
      this.clipSelect.value = String(clip);
      this.trackSelect.replaceChildren(...this.clip.tracks.map((t, i) => el("option", { value: i, text: t.name })));
      this.trackIndex = track;
      this.trackSelect.value = String(track);
      const tr = this.track;
      this.poses = this.array(tr.poses);
      this.ghostPoses = this.array(tr.ghost);
      this.personPoints = this.array(tr.person);
      this.eeError = this.array(tr.ee_error_m);
      this.sourceTime = this.array(tr.source_time);
      this.videoFrame = this.array(tr.video_frame);
      this.slider.max = String(this.duration);
      for (const [name, on] of [["ghost", !!tr.ghost], ["person", !!tr.person]]) {
        this.root.querySelector(".mr-key-" + name).style.display = on ? "" : "none";
        this.root.querySelector(".mr-show-" + name).parentElement.style.display = on ? "" : "none";
      }
      const video = this.clip.video;
      this.videoBox.style.display = video ? "" : "none";
      if (video) this.videoBox.style.aspectRatio = video.width + " / " + video.height;
      this.lastVideoFrame = -1;
      this.resize();
      this.setTime(Math.min(this.time, this.duration));
      if (this.framesDrawn) this.fitTarget();
    }

    setTime(t) {
      this.time = Math.max(0, Math.min(t, this.duration));
      this.dirty = true;
    }

    play(on) {
      if (on && this.time >= this.duration) this.time = 0;
      this.playing = on;
      const ratio = on ? this.playRatio : this.fullRatio;
      if (this.renderer.getPixelRatio() !== ratio) {
        this.renderer.setPixelRatio(ratio);
        this.resize();
      }
      this.playButton.textContent = on ? "pause" : "play";
      this.dirty = true;
    }

    // the keyframes around the current time and the weight of the second one
    span() {
      const n = this.track.n;
      const k = Math.min(this.time / this.track.dt_s, n - 1);
      const k0 = Math.floor(k);
      const k1 = Math.min(k0 + 1, n - 1);
      return [k0, k1, k - k0];
    }

    applyPose(labels = true) {
      const [k0, k1, f] = this.span();
      const pose = (arr, bodies) => {
        const m = bodies.length;
        for (let b = 0; b < m; b++) {
          const a = (k0 * m + b) * 7;
          const c = (k1 * m + b) * 7;
          bodies[b].position.set(
            arr[a] + f * (arr[c] - arr[a]),
            arr[a + 1] + f * (arr[c + 1] - arr[a + 1]),
            arr[a + 2] + f * (arr[c + 2] - arr[a + 2]));
          const sign = arr[a + 3] * arr[c + 3] + arr[a + 4] * arr[c + 4] + arr[a + 5] * arr[c + 5] + arr[a + 6] * arr[c + 6] < 0 ? -1 : 1;
          const q = (i) => arr[a + i] + f * (sign * arr[c + i] - arr[a + i]);
          bodies[b].quaternion.copy(quat(q(3), q(4), q(5), q(6)).normalize());
        }
      };
      pose(this.poses, this.robot.moving);
      this.ghost.group.visible = !!this.ghostPoses && !this.ghost.group.userData.hidden;
      if (this.ghostPoses) pose(this.ghostPoses, this.ghost.moving);
      this.robot.group.visible = !this.robot.group.userData.hidden;
      this.floor.visible = !this.floor.userData.hidden;
      this.person.visible = !!this.personPoints && !this.person.userData.hidden;
      if (this.personPoints) this.posePerson(k0, k1, f);
      if (labels) this.updateLabels(k0, k1, f);
    }

    posePerson(k0, k1, f) {
      const p = this.personPoints;
      const pts = [0, 1, 2, 3].map((j) => {
        const a = (k0 * 4 + j) * 3;
        const c = (k1 * 4 + j) * 3;
        const v = new T.Vector3(
          p[a] + f * (p[c] - p[a]), p[a + 1] + f * (p[c + 1] - p[a + 1]), p[a + 2] + f * (p[c + 2] - p[a + 2]));
        return Number.isFinite(v.x + v.y + v.z) ? v : null;
      });
      pts.forEach((v, j) => {
        this.joints[j].visible = !!v;
        if (v) this.joints[j].position.copy(v);
      });
      this.bones.forEach((bone, j) => {
        const a = pts[j];
        const b = pts[j + 1];
        bone.visible = !!(a && b);
        if (!bone.visible) return;
        const d = new T.Vector3().subVectors(b, a);
        bone.position.copy(a);
        bone.scale.set(1, d.length(), 1);
        bone.quaternion.setFromUnitVectors(Y, d.normalize());
      });
    }

    updateLabels(k0, k1, f) {
      const lerp = (arr) => arr[k0] + f * (arr[k1] - arr[k0]);
      let text = "t " + this.time.toFixed(2) + " / " + this.duration.toFixed(2) + " s";
      if (this.sourceTime) text += " \u00b7 source " + lerp(this.sourceTime).toFixed(2) + " s";
      if (this.eeError) text += " \u00b7 end-effector error " + (100 * lerp(this.eeError)).toFixed(2) + " cm";
      this.timeLabel.textContent = text;
      if (!this.scrubbing) this.slider.value = String(this.time);
      const video = this.clip.video;
      if (video && this.videoFrame) {
        const i = this.videoFrame[f < 0.5 ? k0 : k1];
        if (i !== this.lastVideoFrame) {
          this.videoImg.src = "data:image/jpeg;base64," + video.frames[i];
          this.lastVideoFrame = i;
        }
      }
    }

    // ---- camera ----------------------------------------------------------------------------
    // centre [m] and radius [m] of what the clip shows: the robot's meshes and the person at
    // keyframes spread over the track (the whole sweep), and of one such frame (the median)
    bounds() {
      const all = new T.Box3();
      const radii = [];
      const n = this.track.n;
      const keep = this.time;
      for (let i = 0; i < 24; i++) {
        this.time = Math.round((i * (n - 1)) / 23) * this.track.dt_s;
        this.applyPose(false);
        const box = new T.Box3().setFromObject(this.robot.group);
        if (this.personPoints) this.joints.forEach((j) => { if (j.visible) box.expandByPoint(j.position); });
        radii.push(0.5 * box.getSize(new T.Vector3()).length());
        all.union(box);
      }
      this.time = keep;
      this.applyPose(false);
      radii.sort((a, b) => a - b);
      return [all.getCenter(new T.Vector3()), 0.5 * all.getSize(new T.Vector3()).length(), radii[12]];
    }

    fitTarget() {
      const [centre] = this.bounds();
      this.controls.target.copy(centre);
      this.controls.update();
      this.dirty = true;
    }

    setView(name) {
      const [centre, sweep, frame] = this.bounds();
      const dir = new T.Vector3(...VIEWS[name]).normalize();
      // the robot of one frame large, most of the sweep in view
      const radius = Math.max(0.75 * frame, 0.5 * sweep);
      const dist = radius / Math.sin((this.camera.fov * Math.PI) / 360);
      this.controls.target.copy(centre);
      this.camera.position.copy(centre).addScaledVector(dir, dist);
      this.controls.update();
      this.dirty = true;
    }

    // ---- drawing ---------------------------------------------------------------------------
    loop(now) {
      requestAnimationFrame((t) => this.loop(t));
      const elapsed = this.lastNow === null ? 0 : (now - this.lastNow) / 1000;
      this.lastNow = now;
      if (this.playing) {
        this.setTime(this.time + elapsed * this.speed);
        if (this.time >= this.duration) this.play(false);
      }
      if (!this.dirty) return;
      this.dirty = false;
      this.applyPose();
      this.renderer.render(this.scene, this.camera);
      this.framesDrawn++;
      this.drawTimes.push(now);
      if (this.drawTimes.length > 120) this.drawTimes.shift();
      if (this.firstDrawMs === null) {
        this.firstDrawMs = performance.now();
        this.root.dataset.ready = "1";
      }
      for (const resolve of this.waiters.splice(0)) resolve(this.framesDrawn);
    }

    // a promise of the next frame drawn (one is drawn for it), for tests and scripts
    nextFrame() {
      this.dirty = true;
      return new Promise((resolve) => this.waiters.push(resolve));
    }

    // ---- for tests and scripts -------------------------------------------------------------
    // frames drawn per second over the last (up to) 120 frames
    fps() {
      const t = this.drawTimes;
      return t.length > 1 ? ((t.length - 1) * 1000) / (t[t.length - 1] - t[0]) : 0;
    }

    state() {
      return {
        clip: this.clip.name,
        track: this.track.name,
        time: this.time,
        duration: this.duration,
        playing: this.playing,
        framesDrawn: this.framesDrawn,
        startMs: this.startMs,
        builtMs: this.builtMs,
        firstDrawMs: this.firstDrawMs,
        fps: this.fps(),
        software: this.software,
        bodies: this.robot.moving.map((b) => b.position.toArray()),
      };
    }

    // the robot's bounding box on screen [CSS px, viewport coordinates]
    robotScreenBox() {
      const box = new T.Box3().setFromObject(this.robot.group);
      const rect = this.canvas.getBoundingClientRect();
      let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
      for (let i = 0; i < 8; i++) {
        const v = new T.Vector3(i & 1 ? box.max.x : box.min.x, i & 2 ? box.max.y : box.min.y, i & 4 ? box.max.z : box.min.z);
        v.project(this.camera);
        const x = rect.left + ((v.x + 1) / 2) * rect.width;
        const y = rect.top + ((1 - v.y) / 2) * rect.height;
        x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y);
      }
      const clamp = (v, lo, hi) => Math.max(lo, Math.min(hi, v));
      return {
        x0: clamp(x0, rect.left, rect.right), x1: clamp(x1, rect.left, rect.right),
        y0: clamp(y0, rect.top, rect.bottom), y1: clamp(y1, rect.top, rect.bottom),
      };
    }
  }

  function start() {
    const replays = [];
    for (const root of document.querySelectorAll(".moim-replay[data-replay]")) {
      const data = JSON.parse(document.getElementById(root.dataset.replay).textContent);
      try {
        replays.push(new Replay(root, data));
      } catch (e) { // e.g. no WebGL: the rest of the page stands, the replay says why
        root.replaceChildren(el("p", { class: "note", text: "The 3D replay cannot run here: " + e.message }));
        console.error(e);
      }
    }
    window.moimReplays = replays;
    window.moimReplay = replays[0] || null;
  }

  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", start);
  else start();
})();
