"""Build the artcg hair Blender extension zip, with artcg's numpy-only modules and onnxruntime wheels.

    python integrations/blender/build.py [--out dist] [--platform linux-x64 ...] [--no-wheels]

The zip holds artcg_hair/ plus a copy of artcg/runtime.py, cards.py and
scalp.py, scalp_repair.py and manifold.py (numpy + onnxruntime only) as artcg_hair/_artcg, so the extension
needs no artcg install. Unless --no-wheels, ``pip download`` fetches the
onnxruntime wheels for Blender's Python (3.11) on each platform into wheels/
and the manifest lists them, so Blender installs onnxruntime with the
extension (numpy ships with Blender). Install the zip in Blender: Edit >
Preferences > Get Extensions > Install from Disk.
"""

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
PLATFORMS = {  # Blender platform name -> pip platform tag
    "linux-x64": "manylinux_2_28_x86_64",
    "windows-x64": "win_amd64",
    "macos-arm64": "macosx_13_0_arm64",
}
VENDORED = ("activity.py", "config.py", "files.py", "runtime.py", "manifold.py", "cards.py", "scalp.py",
            "scalp_repair.py", "generate.py", "experiment.py")


def build(out, platforms, wheels=True, onnxruntime="1.32.0"):
    stage = tempfile.mkdtemp()
    pkg = os.path.join(stage, "artcg_hair")
    shutil.copytree(os.path.join(HERE, "artcg_hair"), pkg, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    vendor = os.path.join(pkg, "_artcg")
    os.makedirs(vendor)
    with open(os.path.join(vendor, "__init__.py"), "w") as f:
        f.write('"""artcg modules bundled with the Blender extension (copied by build.py; do not edit)."""\n')
    for name in VENDORED:
        shutil.copy(os.path.join(ROOT, "artcg", name), vendor)
    manifest_path = os.path.join(pkg, "blender_manifest.toml")
    manifest = open(manifest_path).read()
    if wheels:
        wdir = os.path.join(pkg, "wheels")
        for plat in platforms:
            subprocess.run([sys.executable, "-m", "pip", "download", f"onnxruntime=={onnxruntime}", "--no-deps",
                            "--only-binary=:all:", "--python-version", "3.11", "--platform", PLATFORMS[plat],
                            "-d", wdir, "-q"], check=True)
        names = sorted(os.listdir(wdir))
        listing = ("wheels = [\n" + "".join(f'  "./wheels/{n}",\n' for n in names) + "]\n"
                   + "platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]\n")
        manifest = re.sub(r"^# wheels = \[\]\n", listing, manifest, flags=re.M)
    with open(manifest_path, "w") as f:
        f.write(manifest)
    version = re.search(r'^version = "([^"]+)"', manifest, re.M).group(1)
    os.makedirs(out, exist_ok=True)
    target = os.path.join(out, f"artcg_hair-{version}.zip")
    tmp = target + ".tmp"
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for folder, _, files in os.walk(pkg):
            for name in files:
                full = os.path.join(folder, name)
                z.write(full, os.path.relpath(full, pkg))  # the manifest sits at the zip's root
    os.replace(tmp, target)
    shutil.rmtree(stage)
    return target


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "dist"))
    ap.add_argument("--platform", nargs="+", choices=sorted(PLATFORMS), default=sorted(PLATFORMS))
    ap.add_argument("--no-wheels", action="store_true", help="leave onnxruntime to Blender's environment")
    args = ap.parse_args()
    print(f"wrote {build(args.out, args.platform, not args.no_wheels)}")


if __name__ == "__main__":
    main()
