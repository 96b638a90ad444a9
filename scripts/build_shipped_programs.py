"""Build the compiled programs shipped with occjax (``occjax/shipped/``, see ``occjax.shipped``).

    python scripts/build_shipped_programs.py [--check]

Runs ``occjax demo`` and ``occjax locate --json datasets/default`` in a fresh interpreter with
empty export and JAX caches (every compilation stored: minimum compile time 0), noting each
exported program's key and module; then, in a second interpreter, loads each exported program
the way ``compiled.prefetch`` does and notes the JAX persistent-cache keys it reads (its
XLA:CPU executables). Writes ``occjax/shipped/``: ``manifest.json`` (the guard: library versions,
backend, x64, XLA_FLAGS and this host's CPU features; per program its key, files and the sha1 of
every occjax source file its module imports), ``export/*.jaxexport`` and ``xla/*-cache``.
Re-run it after editing a file the programs depend on (``tests/test_shipped.py`` says which);
~1 min of CPU. ``--check`` only reports whether the shipped programs are current.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from occjax import shipped  # noqa: E402  (this checkout's occjax)

WORKLOAD = [["demo"], ["locate", "--json", "--no-progress", str(ROOT / "datasets" / "default")]]

_SETUP = r"""
import json, sys
import jax
import occjax
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
from occjax import compiled, shipped
"""

# the workload, noting every exported program (key and module of its function)
_RUN = (
    _SETUP
    + r"""
seen = {}
load = compiled._load_or_export
def noted(key, jitted, treedef, leaves, static, options):
    fn = getattr(jitted, "__wrapped__", jitted)
    path = compiled._local_path(compiled.cache_dir(), key[0], repr(key))
    seen[repr(key)] = {"label": key[0], "module": fn.__module__, "file": path.name}
    return load(key, jitted, treedef, leaves, static, options)
compiled._load_or_export = noted
from occjax.cli import main
for argv in json.loads(sys.argv[1]):
    assert main(argv) == 0, argv
print(json.dumps({"programs": seen, "guard": shipped.guard(), "stats": dict(compiled.STATS)}))
"""
)

# each exported program loaded as compiled.prefetch loads it, noting the persistent-cache keys read
_KEYS = (
    _SETUP
    + r"""
from pathlib import Path
from jax._src import compiler
keys = []
hit, miss = compiler.log_persistent_cache_hit, compiler.log_persistent_cache_miss
compiler.log_persistent_cache_hit = lambda name, key: (keys.append(key), hit(name, key))[1]
compiler.log_persistent_cache_miss = lambda name, key: (keys.append(("miss", key)), miss(name, key))[1]
out = {}
for p in sorted(Path(sys.argv[1]).glob("*.jaxexport")):
    keys.clear()
    compiled._load_compiled(p)
    out[p.name] = list(keys)
print(json.dumps(out))
"""
)


def _child(script: str, env: dict, *args: str) -> dict:
    r = subprocess.run([sys.executable, "-c", script, *args], env=env, capture_output=True, text=True, cwd=ROOT)
    if r.returncode != 0:
        raise SystemExit(f"build child failed:\n{r.stderr[-4000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def build() -> dict:
    with tempfile.TemporaryDirectory(prefix="occjax-ship-") as tmp:
        tmp = Path(tmp)
        env = {
            **os.environ,
            "PYTHONPATH": str(ROOT),
            "OCCJAX_EXPORT_CACHE": str(tmp / "export"),
            "OCCJAX_JAX_CACHE": str(tmp / "jax"),
            "OCCJAX_SHIPPED": "0",  # made here, not copied from the old build
            "OCCJAX_PRECOMPILE": "0",
            "OCCJAX_PREFETCH": "0",
        }
        env.pop("XLA_FLAGS", None)
        run = _child(_RUN, env, json.dumps(WORKLOAD))
        keys = _child(_KEYS, env, str(tmp / "export"))
        programs = {}
        for key_repr, info in run["programs"].items():
            label, name = info["label"], info["file"]
            xla = keys[name]
            if any(isinstance(k, list) for k in xla):
                raise SystemExit(f"{label}: an executable missing from the build cache: {xla}")
            pk = shipped.program_key(key_repr)
            programs[pk] = {
                "label": label,
                "key": key_repr,
                "module": info["module"],
                "export": f"{name.split('-')[0]}-{pk}.jaxexport",
                "xla": [f"{k}-cache" for k in xla],
                "deps": {rel: shipped.file_sha1(rel) for rel in shipped.source_closure(info["module"])},
                "_src": name,
            }
        out = shipped.SHIPPED
        # an executable of an unchanged key keeps its old file (a cache entry holds its compile
        # time, so a rebuild would rewrite every binary in the repository's history)
        old = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} if out.is_dir() else {}
        shutil.rmtree(out, ignore_errors=True)
        (out / "export").mkdir(parents=True)
        (out / "xla").mkdir()
        for entry in programs.values():
            shutil.copyfile(tmp / "export" / entry.pop("_src"), out / "export" / entry["export"])
            for x in entry["xla"]:
                rel = Path("xla") / x
                if rel in old:
                    (out / rel).write_bytes(old[rel])
                else:
                    shutil.copyfile(tmp / "jax" / x, out / rel)
        manifest = {
            "about": "built by scripts/build_shipped_programs.py; see occjax/shipped.py",
            "workload": [["occjax", *a[:-1], "datasets/default"] if len(a) > 1 else ["occjax", *a] for a in WORKLOAD],
            "guard": run["guard"],
            "programs": dict(sorted(programs.items(), key=lambda kv: kv[1]["label"])),
        }
        (out / "manifest.json").write_text(json.dumps(manifest, indent=1, sort_keys=False) + "\n")
        return manifest


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only report whether the shipped programs are current")
    args = ap.parse_args()
    if args.check:
        problems = shipped.problems()
        print("\n".join(problems) or "shipped programs current")
        raise SystemExit(1 if problems else 0)
    m = build()
    files = [p for p in shipped.SHIPPED.rglob("*") if p.is_file()]
    size = sum(p.stat().st_size for p in files)
    for e in m["programs"].values():
        print(f"{e['label']}: {e['export']} + {len(e['xla'])} executable(s), {len(e['deps'])} source files")
    print(f"wrote {shipped.SHIPPED}: {len(files)} files, {size / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
