"""Rebuild moim's vendored three.js: ``moim/viewer/assets/three.min.js`` and its licence.

Usage (from the repo root; needs ``npm`` and the npm registry, nothing else)::

    python tools/vendor_threejs.py            # writes moim/viewer/assets/three.min.js
    python tools/vendor_threejs.py --check    # exit 1 if the committed file differs

npm's ``three`` ships ES modules only (``build/three.module.js`` imports ``three.core.js``),
which a page opened from a plain file cannot load (module scripts from ``file://`` are
blocked). This script installs ``three`` and ``esbuild`` at the pinned versions into a
temporary folder and bundles the classes the replay uses (:data:`EXPORTS`, plus three's
``OrbitControls`` addon) into one minified classic script that defines the global
``THREE``: 0.57 MB instead of the 2.2 MB of the two module files.
The bundle's first line names the versions; ``moim/viewer/assets/README.md`` the provenance.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

THREE_VERSION = "0.188.0"  # npm "three" (r188)
ESBUILD_VERSION = "0.28.2"
ASSETS = Path(__file__).resolve().parent.parent / "moim" / "viewer" / "assets"
EXPORTS = (
    "AmbientLight",
    "Box3",
    "BoxGeometry",
    "BufferAttribute",
    "BufferGeometry",
    "CapsuleGeometry",
    "Color",
    "CylinderGeometry",
    "DirectionalLight",
    "GridHelper",
    "Group",
    "HemisphereLight",
    "Mesh",
    "MeshLambertMaterial",
    "PerspectiveCamera",
    "Quaternion",
    "SRGBColorSpace",
    "Scene",
    "SphereGeometry",
    "Vector3",
    "WebGLRenderer",
)
ENTRY = (
    "export {\n  "
    + ",\n  ".join(EXPORTS)
    + "\n} from 'three';\n"
    + "export { OrbitControls } from 'three/addons/controls/OrbitControls.js';\n"
)
BANNER = (
    f"/* three.js r{THREE_VERSION.split('.')[1]} (npm three@{THREE_VERSION}, MIT licence: "
    "three.LICENSE): the classes of moim's replay, bundled as the global THREE by "
    f"tools/vendor_threejs.py with esbuild {ESBUILD_VERSION} */"
)


def build(work: Path) -> tuple[str, str]:
    """(bundle text, licence text) built in the folder ``work``."""
    npm = shutil.which("npm")
    if npm is None:
        raise SystemExit("vendor_threejs: npm is not on PATH (Debian: apt-get install npm)")
    subprocess.run(
        [npm, "install", "--no-save", "--no-audit", "--no-fund", "--prefix", str(work),
         f"three@{THREE_VERSION}", f"esbuild@{ESBUILD_VERSION}"],
        check=True,
        stdout=subprocess.DEVNULL,
    )  # fmt: skip
    (work / "entry.js").write_text(ENTRY)
    out = work / "three.min.js"
    subprocess.run(
        [str(work / "node_modules" / ".bin" / "esbuild"), str(work / "entry.js"), "--bundle",
         "--minify", "--format=iife", "--global-name=THREE", "--legal-comments=none",
         f"--banner:js={BANNER}", f"--outfile={out}", "--log-level=warning"],
        check=True,
    )  # fmt: skip
    licence = (work / "node_modules" / "three" / "LICENSE").read_text()
    return out.read_text(), licence


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with the committed files")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="moim-three-") as tmp:
        bundle, licence = build(Path(tmp))
    files = {ASSETS / "three.min.js": bundle, ASSETS / "three.LICENSE": licence}
    if args.check:
        stale = [p for p, text in files.items() if not p.is_file() or p.read_text() != text]
        for p in stale:
            print(f"vendor_threejs: {p} differs from a fresh build", file=sys.stderr)
        return 1 if stale else 0
    for p, text in files.items():
        p.write_text(text)
        print(f"wrote {p} ({p.stat().st_size / 1e3:.0f} kB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
