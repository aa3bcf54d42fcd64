"""The cases of tools/fault_campaign.py: the workspace they run in, and one generator per
kind of fault, each a list of :class:`Case` made from the workspace's own files (so a
new file in a store is a new case without an edit here)."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SEGMENT = ["--segment-arcmin", "20"]
SMALL = ["--spp", "4", "--angles-deg", "-1:1:5"]


@dataclass
class Case:
    """One command against the workspace and what it may do.

    ``expect``: "refuse" (exit 2 required), "ok" (exit 0 required) or "any" (either,
    judged on tracebacks, hangs, data loss and messages alone); ``allowed``: paths
    (relative to the workspace) an exit 0 may write; ``prepare(work, case_dir)`` makes
    the case's damaged copy; ``cleanup(work)`` removes it.
    """

    kind: str
    name: str
    args: list[str]
    expect: str = "any"
    allowed: tuple[str, ...] = ()
    prepare: Callable[[Path, Path], None] | None = None
    cleanup: Callable[[Path], None] | None = None
    child: bool = False
    signal_after_s: float | None = None
    signal: int = signal.SIGTERM
    fsize_limit: int | None = None
    tags: dict = field(default_factory=dict)


def _cli(work: Path, *args: str) -> None:
    done = subprocess.run([sys.executable, "-m", "sunstrip.cli", *args], cwd=work,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True,
                          text=True)
    if done.returncode:
        raise SystemExit(f"workspace: sunstrip {' '.join(args)} failed:\n{done.stdout}"
                         f"{done.stderr}")


def build_workspace(work: Path) -> Path:
    """d (feng1987_mono, 21 angles, exposed x4) and its calibration c.json; t, d's
    held-out sweep (exposed, another seed); m.json, d's error model; o, another design
    (100 pixels) and its calibration co.json; xy, a two-axis render; big, a longer sweep
    for the interruptions; scene.toml and study.toml."""
    work.mkdir(parents=True, exist_ok=True)
    if (work / "m.json").exists():
        return work
    preset = (ROOT / "scenes" / "feng1987_mono.toml").read_text()
    (work / "scene.toml").write_text(preset)
    (work / "o.toml").write_text(preset.replace("n_pixels = 150", "n_pixels = 100"))
    (work / "study.toml").write_text(
        'base = "feng1987_mono"\ncombine = "product"\n\n[vary]\n'
        '"ccd.pitch_um" = [20.0, 27.0]\n\n[settings]\nsweep_count = 41\n'
        'realizations = 20\nsweep_realizations = 2\n')
    steps = [
        ["render", "feng1987_mono", "--out", "d", "--spp", "4", "--angles-deg", "-1:1:21"],
        ["render", "feng1987_mono", "--out", "t", "--spp", "4", "--angles-deg",
         "-0.95:0.95:20"],
        ["render", "o.toml", "--out", "o", "--spp", "4", "--angles-deg", "-0.5:0.5:21"],
        ["render", "feng1987_2axis", "--out", "xy", "--spp", "4", "--angles-deg", "-1:1:9"],
        ["render", "feng1987_mono", "--out", "big", "--spp", "16", "--angles-deg",
         "-1.2:1.2:2401"],
        ["expose", "d", "--realizations", "4", "--seed", "1"],
        ["expose", "t", "--realizations", "4", "--seed", "2"],
        ["expose", "o", "--realizations", "2"],
        ["expose", "big", "--realizations", "2"],
        ["calibrate", "d", "--out", "c.json", *SEGMENT],
        ["calibrate", "o", "--out", "co.json", *SEGMENT],
        ["error-model", "d", "--cal", "c.json", "--test", "t", "--out", "m.json", "--force"],
    ]
    for args in steps:
        _cli(work, *args)
    (work / PRISTINE).mkdir()
    for name in RESTORED:
        shutil.copy2(work / name, work / PRISTINE / name)
    os.symlink("t/manifest.json", work / "link_manifest")
    os.symlink("t", work / "link_dir")
    return work


PRISTINE = ".pristine"
"""Where the workspace keeps copies of the user's files a case may replace."""
RESTORED = ("c.json", "m.json", "study.toml")


def restore(work: Path) -> None:
    """Put back any of :data:`RESTORED` a case replaced (legitimately: an old output)."""
    for name in RESTORED:
        kept = work / PRISTINE / name
        if not (work / name).is_file() or (work / name).read_bytes() != kept.read_bytes():
            if (work / name).is_dir():
                shutil.rmtree(work / name)
            shutil.copy2(kept, work / name)


def _files(root: Path) -> list[str]:
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*")
                  if p.is_file() and p.name != ".lock")


# -- kind: targets (an output path into data) ------------------------------------------

WRITERS = {
    "calibrate": (["calibrate", "d", *SEGMENT, "--out"], "file"),
    "reduce": (["reduce", "d", "--cal", "c.json", "--out"], "file"),
    "error-model": (["error-model", "d", "--cal", "c.json", "--test", "t", "--force",
                     "--out"], "file"),
    "error-model 42": (["error-model", "m.json", "--format", "42", "--out"], "file"),
    "inspect": (["inspect", "d", "--out"], "dir"),
    "coupling": (["coupling", "xy", "--out"], "dir"),
    "render": (["render", "feng1987_mono", *SMALL, "--out"], "dir"),
    "trade": (["trade", "study.toml", "--workers", "1", "--out"], "dir"),
}


def targets(work: Path) -> list[Case]:
    chunk = next(f for f in _files(work / "t") if f.startswith("exposed.zarr/dn/c"))
    bad = ["t/manifest.json", "t/frames.exr", "t/exposed.zarr", "t/exposed.zarr/zarr.json",
           "t/exposed.zarr/dn/zarr.json", f"t/{chunk}", "t/.lock", "t", "t/sub/x.json",
           "t/.hidden.json", "c.json", "m.json", "d/manifest.json", "d/frames.exr",
           "d/exposed.zarr", "link_manifest", "link_dir/x.json", "t/../t/frames.exr",
           "study.toml", "xy/manifest.json", "xy", "d/exposed.zarr/dn"]
    files = ("c.json", "m.json", "study.toml")  # a user's files: data only to their readers
    cases = []
    for name, (args, kind) in WRITERS.items():
        for target in bad:
            mine = ((target in files and target not in args)  # an old output: replaced
                    or (kind == "dir" and target in args[:2]))  # figures into its dataset
            siblings = str(Path(target).with_suffix("")) + "."  # .parquet, .notes.txt
            cases.append(Case("targets", f"{name} --out {target}", [*args, target],
                              expect="any" if mine else "refuse",
                              allowed=(target, siblings) if mine else ()))
        fresh = "new/out.json" if kind == "file" else "new/out"
        cases.append(Case("targets", f"{name} --out {fresh}", [*args, fresh], expect="ok",
                          allowed=("new",), prepare=lambda w, c: (w / "new").mkdir(),
                          cleanup=lambda w: shutil.rmtree(w / "new")))
    return cases


# -- kind: damage (a dataset's files damaged, then read) -------------------------------

READERS = {
    "inspect": ["inspect", "case/d"],
    "inspect --figures": ["inspect", "case/d", "--out", "case/figs"],
    "calibrate": ["calibrate", "case/d", "--out", "case/c2.json", *SEGMENT],
    "reduce": ["reduce", "case/d", "--cal", "c.json", "--out", "case/a.csv"],
    "error-model": ["error-model", "case/d", "--cal", "c.json", "--test", "t", "--force",
                    "--out", "case/m2.json"],
    "expose": ["expose", "case/d", "--realizations", "2"],
}
OUTPUTS = {"inspect --figures": ("case/figs",), "calibrate": ("case/c2.json",),
           "reduce": ("case/a.csv", "case/a.parquet"), "error-model": ("case/m2.json",),
           "expose": ("case/d/exposed.zarr",)}


def _copy_then(damage: Callable[[Path], None]) -> Callable[[Path, Path], None]:
    def prepare(work: Path, case_dir: Path) -> None:
        shutil.rmtree(case_dir, ignore_errors=True)
        case_dir.mkdir()
        shutil.copytree(work / "d", case_dir / "d", symlinks=True)
        (case_dir / "d" / ".lock").unlink(missing_ok=True)
        damage(case_dir / "d")
    return prepare


def _remove_case(work: Path) -> None:
    shutil.rmtree(work / "case", ignore_errors=True)


def _file_damages(work: Path) -> dict[str, Callable[[Path], None]]:
    def delete(rel):
        return lambda d: (d / rel).unlink()

    def truncate(rel):
        def f(d):
            data = (d / rel).read_bytes()
            (d / rel).write_bytes(data[:len(data) // 2])
        return f

    def empty(rel):
        return lambda d: (d / rel).write_bytes(b"")

    def flip(rel):
        def f(d):
            data = bytearray((d / rel).read_bytes())
            if data:
                data[len(data) // 2] ^= 0x10
            (d / rel).write_bytes(bytes(data))
        return f

    def as_dir(rel):
        def f(d):
            (d / rel).unlink()
            (d / rel).mkdir()
        return f

    def swap(rel):
        def f(d):
            shutil.copyfile(work / "t" / rel, d / rel)
        return f

    def differs(rel):  # another dataset's file, where it has one that is not the same
        other = work / "t" / rel
        return other.is_file() and other.read_bytes() != (work / "d" / rel).read_bytes()

    out = {}
    for rel in _files(work / "d"):
        for how, make in (("deleted", delete), ("truncated", truncate), ("emptied", empty),
                          ("bit-flipped", flip), ("a directory", as_dir),
                          ("another dataset's", swap)):
            if how != "another dataset's" or differs(rel):
                out[f"{rel} {how}"] = make(rel)
    return out


def _json_damages(name: str, keys: list[str]) -> dict[str, Callable[[Path], None]]:
    def edit(key, value):
        def f(d):
            record = json.loads((d / name).read_text())
            if value is _REMOVE:
                record.pop(key)
            else:
                record[key] = value
            (d / name).write_text(json.dumps(record))
        return f

    return {f"{name}: {k} {label}": edit(k, v) for k in keys
            for label, v in (("removed", _REMOVE), ("null", None), ("a string", "x"))}


_REMOVE = object()


#: Manifest keys layout 1 had not (a manifest without them is layout 1's, still read).
LAYOUT_1_LACKS = ("schema_version", "non_finite_pixels")


def damage(work: Path) -> list[Case]:
    manifest = json.loads((work / "d" / "manifest.json").read_text())
    damages = _file_damages(work) | _json_damages("manifest.json", list(manifest))
    cases = []
    for reader, args in READERS.items():
        for what, hurt in damages.items():
            in_store = what.startswith("exposed.zarr")
            coordinate = in_store and "angle" in what
            benign_json = what.endswith(".json bit-flipped") or "a string" in what
            legacy = any(f"manifest.json: {k} removed" == what for k in LAYOUT_1_LACKS)
            if reader == "expose" and in_store:
                expect = "any"  # expose replaces the exposure
            elif legacy:
                expect = "any"  # the manifest then reads as layout 1's, which is valid
            elif benign_json or (coordinate and reader.startswith("inspect")):
                expect = "any"
            else:
                expect = "refuse"
            if ": " in what and reader not in ("inspect", "reduce", "expose"):
                continue  # the manifest's fields: three readers are enough
            allowed = OUTPUTS.get(reader, ())
            if legacy and reader == "expose":
                allowed += ("case/d/manifest.json",)  # expose rewrites a layout-1 manifest
            cases.append(Case("damage", f"{reader} on {what}", list(args), expect=expect,
                              allowed=allowed, prepare=_copy_then(hurt),
                              cleanup=_remove_case))
    return cases


# -- kind: records (a calibration or a model's fields) ---------------------------------

def _leaves(record, prefix=()):
    if isinstance(record, dict):
        for k, v in record.items():
            yield from _leaves(v, (*prefix, k))
    elif isinstance(record, list) and record and not isinstance(record[0], (dict, list)):
        yield prefix, record
    elif isinstance(record, list):
        for i, v in enumerate(record):
            yield from _leaves(v, (*prefix, i))
    else:
        yield prefix, record


def _set(record, path, value):
    for k in path[:-1]:
        record = record[k]
    if value is _REMOVE:
        del record[path[-1]]
    else:
        record[path[-1]] = value


def _mutations(value) -> list[tuple[str, object, str]]:
    """(label, new value, expectation) for one field."""
    if isinstance(value, list):
        return [("one element NaN", [*value[:-1], math.nan], "refuse"),
                ("shortened", value[:-1],  # numbers: a table's shape; words: notes
                 "refuse" if len(value) > 2 and not isinstance(value[0], str) else "any"),
                ("removed", _REMOVE, "any"), ("null", None, "any")]
    out = [("removed", _REMOVE, "any"), ("null", None, "any"), ("a list", [1, 2], "any")]
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        out += [("NaN", math.nan, "refuse"), ("a string", "x", "refuse"), ("-1", -1, "any"),
                ("1e300", 1e300, "any"), ("0", 0, "any")]
    else:
        out += [("another string", "zz", "any"), ("a number", 7, "any")]
    return out


def _record_cases(work: Path, name: str, args: list[str], outputs: tuple[str, ...]
                  ) -> list[Case]:
    record = json.loads((work / name).read_text())
    cases = []
    for path, value in _leaves(record):
        for label, new, expect in _mutations(value):
            def prepare(w, case_dir, path=path, new=new):
                shutil.rmtree(case_dir, ignore_errors=True)
                case_dir.mkdir()
                damaged = json.loads((w / name).read_text())
                _set(damaged, path, new)
                (case_dir / name).write_text(json.dumps(damaged))
            dotted = ".".join(map(str, path))
            cases.append(Case("records", f"{name}: {dotted} {label}", args, expect=expect,
                              allowed=outputs, prepare=prepare, cleanup=_remove_case))
    return cases


def records(work: Path) -> list[Case]:
    return (_record_cases(work, "c.json", ["reduce", "d", "--cal", "case/c.json", "--out",
                                           "case/a.csv"], ("case/a.csv", "case/a.parquet"))
            + _record_cases(work, "m.json", ["error-model", "case/m.json", "--format", "42",
                                             "--out", "case/m.txt"],
                             ("case/m.txt", "case/m.notes.txt")))


# -- kind: options (hostile values on the command line) --------------------------------

HOSTILE = ["nan", "inf", "-inf", "-1", "0", "1e300", "abc", ""]
OPTIONS = {
    "render": (["render", "feng1987_mono", "--out", "case/r", "--angles-deg", "-1:1:5"],
               ["--spp", "--seed"], ("case",)),
    "render angles": (["render", "feng1987_mono", "--out", "case/r", "--spp", "4"],
                      ["--angles-deg"], ("case",)),
    "expose": (["expose", "case/d"], ["--realizations", "--seed", "--workers"], ("case",)),
    "calibrate": (["calibrate", "d", "--out", "case/c.json", *SEGMENT],
                  ["--threshold-fraction", "--threshold", "--estimator", "--kind", "--channel",
                   "--field"], ("case",)),
    "calibrate segment": (["calibrate", "d", "--out", "case/c.json"], ["--segment-arcmin"],
                          ("case",)),
    "reduce": (["reduce", "d", "--cal", "c.json", "--out", "case/a.csv"],
               ["--channel", "--field"], ("case",)),
    "error-model": (["error-model", "d", "--cal", "c.json", "--test", "t", "--force", "--out",
                     "case/m.json"],
                    ["--sigma-bin-deg", "--quantisation-arcsec", "--frame-period-ms",
                     "--latency-frames", "--filter-alpha", "--mounting-deg", "--mounting-seq",
                     "--cross-field-deg", "--format"], ("case",)),
    "error-model 42": (["error-model", "m.json", "--format", "42", "--out", "case/m.txt"],
                       ["--dtsim"], ("case",)),
    "trade": (["trade", "study.toml", "--out", "case/tr"], ["--workers", "--fidelity"],
              ("case",)),
    "reproduce": (["reproduce", "feng1987", "--quick", "--out", "case/rp"], ["--workers"],
                  ("case",)),
}
#: Values a command may take (the case is then judged without "refuse"), per option.
ACCEPTED = {("--seed", "0"), ("--threshold", "0"), ("--quantisation-arcsec", "0"),
            ("--latency-frames", "0"), ("--mounting-seq", "0")}


def _copy_d(work: Path, case_dir: Path) -> None:
    shutil.rmtree(case_dir, ignore_errors=True)
    case_dir.mkdir()
    shutil.copytree(work / "d", case_dir / "d", symlinks=True)


def options(work: Path) -> list[Case]:
    cases = []
    for name, (args, opts, allowed) in OPTIONS.items():
        for opt in opts:
            for value in HOSTILE:
                if name in ("trade", "reproduce") and value in ("0", "-1"):
                    continue  # refused the same way as the others; not a run of minutes
                expect = "any" if (opt, value) in ACCEPTED else "refuse"
                if name == "reproduce" and value in ("1e300",):
                    expect = "refuse"
                cases.append(Case("options", f"{name} {opt} {value!r}",
                                  [*args, opt, value], expect=expect, allowed=allowed,
                                  prepare=_copy_d if name == "expose" else None,
                                  cleanup=_remove_case))
    return cases


# -- kind: scenes (a scene file's values) ---------------------------------------------

def scenes(work: Path) -> list[Case]:
    lines = (work / "scene.toml").read_text().splitlines()
    cases = []
    for i, line in enumerate(lines):
        text = line.split("#", 1)[0].strip()
        if "=" not in text or text.startswith("["):
            continue
        key, value = (s.strip() for s in text.split("=", 1))
        numeric = value.lstrip("+-").replace(".", "", 1).replace("e", "", 1).isdigit()
        variants = [("removed", None), (f"{key}x (a typo)", f"{key}x = {value}")]
        if numeric:
            variants += [("nan", f"{key} = nan"), ("-1", f"{key} = -1"),
                         ("1e300", f"{key} = 1e300"), ("0", f"{key} = 0"),
                         ("a string", f'{key} = "x"')]
        else:
            variants += [("a number", f"{key} = 7"), ("an empty string", f'{key} = ""')]
        for label, new in variants:
            def prepare(w, case_dir, i=i, new=new):
                shutil.rmtree(case_dir, ignore_errors=True)
                case_dir.mkdir()
                mutated = list(lines)
                if new is None:
                    del mutated[i]
                else:
                    mutated[i] = new
                (case_dir / "scene.toml").write_text("\n".join(mutated) + "\n")
            expect = "refuse" if label in ("nan", "a string") or "typo" in label else "any"
            cases.append(Case("scenes", f"line {i + 1} {key}: {label}",
                              ["render", "case/scene.toml", "--out", "case/r", "--spp", "4",
                               "--angles-deg", "-0.5:0.5:3"], expect=expect,
                              allowed=("case",), prepare=prepare, cleanup=_remove_case))
    return cases


# -- kind: signals, disks, locks (child processes) -------------------------------------

def _copy_big(work: Path, case_dir: Path) -> None:
    shutil.rmtree(case_dir, ignore_errors=True)
    case_dir.mkdir()
    shutil.copytree(work / "big", case_dir / "big", symlinks=True)


def signals(work: Path) -> list[Case]:
    cases = []
    jobs = {
        "expose": (["expose", "case/big", "--realizations", "64", "--workers", "2"],
                   _copy_big, ()),
        "expose serial": (["expose", "case/big", "--realizations", "64", "--workers", "1"],
                          _copy_big, ()),
        "render": (["render", "feng1987_mono", "--out", "case/r", "--spp", "64",
                    "--angles-deg", "-1:1:801"], lambda w, c: c.mkdir(exist_ok=True), ()),
        "reduce": (["reduce", "case/big", "--out", "case/a.csv"], _copy_big, ()),
        "calibrate": (["calibrate", "case/big", "--out", "case/c.json"], _copy_big, ()),
        "trade": (["trade", "study.toml", "--out", "case/tr", "--workers", "2"],
                  lambda w, c: c.mkdir(exist_ok=True), ()),
    }
    for name, (args, prepare, _) in jobs.items():
        for sig, label in ((signal.SIGTERM, "SIGTERM"), (signal.SIGINT, "SIGINT")):
            for after in (1.5, 4.0):
                cases.append(Case("signals", f"{name}: {label} after {after} s", args,
                                  allowed=("case",), prepare=prepare, cleanup=_remove_case,
                                  child=True, signal_after_s=after, signal=sig))
    return cases


def disks(work: Path) -> list[Case]:
    jobs = {
        "render": (["render", "feng1987_mono", "--out", "case/r", *SMALL], None),
        "render over d": (["render", "feng1987_mono", "--out", "case/d", "--force", *SMALL],
                          _copy_d),
        "expose": (["expose", "case/d", "--realizations", "8"], _copy_d),
        "calibrate": (["calibrate", "d", "--out", "case/c.json", *SEGMENT], None),
        "reduce": (["reduce", "d", "--cal", "c.json", "--out", "case/a.csv"], None),
        "inspect": (["inspect", "d", "--out", "case/figs"], None),
        "error-model": (["error-model", "d", "--cal", "c.json", "--test", "t", "--force",
                         "--out", "case/m.json"], None),
        "trade": (["trade", "study.toml", "--out", "case/tr", "--workers", "1"], None),
    }
    cases = []
    for name, (args, prepare) in jobs.items():
        for limit in (0, 1024, 65536, 1 << 20):
            cases.append(Case("disks", f"{name}: files limited to {limit} bytes", args,
                              allowed=("case",),
                              prepare=prepare or (lambda w, c: c.mkdir(exist_ok=True)),
                              cleanup=_remove_case, child=True, fsize_limit=limit))
    return cases


def locks(work: Path) -> list[Case]:
    """Each command on a dataset whose writer's lock another process holds."""
    commands = {
        "expose": ["expose", "case/d"], "render": ["render", "feng1987_mono", "--out",
                                                   "case/d", "--force", *SMALL],
        "inspect": ["inspect", "case/d"], "calibrate": ["calibrate", "case/d", "--out",
                                                        "case/c.json", *SEGMENT],
        "reduce": ["reduce", "case/d", "--cal", "c.json", "--out", "case/a.csv"],
        "error-model": ["error-model", "case/d", "--cal", "c.json", "--test", "t", "--force",
                        "--out", "case/m.json"],
        "calibrate --out into it": ["calibrate", "d", "--out", "case/d/c.json", *SEGMENT],
    }
    holder: dict[str, subprocess.Popen] = {}

    def prepare(work: Path, case_dir: Path) -> None:
        _copy_d(work, case_dir)
        (case_dir / "d" / ".lock").unlink(missing_ok=True)
        code = (f"import sys, time; sys.path.insert(0, {str(ROOT)!r}); "
                "from sunstrip.datasets.lock import DirLock; "
                f"l = DirLock({str(case_dir / 'd')!r}, 'expose', exclusive=True); "
                "print('held', flush=True); time.sleep(600)")
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                                text=True)
        proc.stdout.readline()
        holder["p"] = proc

    def cleanup(work: Path) -> None:
        holder.pop("p").kill()
        _remove_case(work)

    return [Case("locks", f"{name} while another expose holds it", args, expect="refuse",
                 prepare=prepare, cleanup=cleanup) for name, args in commands.items()]


KINDS = {"targets": targets, "damage": damage, "records": records, "options": options,
         "scenes": scenes, "locks": locks, "disks": disks, "signals": signals}
