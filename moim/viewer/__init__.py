"""Viewing: the 3D replay of rollouts and references in a browser (``moim view``).

:mod:`moim.viewer.scene` computes what is drawn (MuJoCo geometry and forward kinematics at the
display rate), :mod:`moim.viewer.page` makes self-contained pages of it (three.js, vendored in
``assets/``), :mod:`moim.viewer.server` serves one on 127.0.0.1, and
:mod:`moim.viewer.browser` drives a headless Chromium for tests and screenshots.

Why three.js. The replay must open from a plain file, offline, in any browser, beside the
verdict and the tables, with the real iiwa meshes, the ghost and the person's skeleton:

- **three.js** (npm ``three``, MIT): one 0.58 MB classic script (the classes used, bundled
  and minified by ``tools/vendor_threejs.py``); it draws MuJoCo's compiled meshes as they
  are (the iiwa's 8 visual meshes, 14.8k triangles, with normals creased on the host: 0.42 MB
  of base64 in the page, no decimation needed), any overlay (ghost, skeleton) is a few
  lines, and it is the most used WebGL library. Upkeep: the replay uses only long-stable
  classes (meshes, Lambert material, orbit controls); a new version is ``THREE_VERSION`` in
  the tool and a rebuild.
- MuJoCo Studio's web client (``mujoco-studio-wasm``, in the mujoco 4.0.1 wheel): full
  MuJoCo rendering (Filament), but 6.8 MB of WebAssembly + JS, built with pthreads that need
  cross-origin-isolation headers (so a server, not a file), and it renders a *simulation*
  streamed from a Python ``WebViewer`` over WebSockets, not a recorded replay with overlays.
- viser / mjviser (mjlab's viewer): a Python server streaming to a browser client over
  WebSockets: needs the process running, no static file; a large extra dependency tree.
- Brax's ``brax.io.html``: itself three.js (ES modules, with lil-gui, fetched from
  jsDelivr) over Brax's ``System`` JSON and every physics state; made offline it is this
  choice again, with Brax's scene format instead of MuJoCo's geoms and no ghost or person.
"""
