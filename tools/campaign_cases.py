"""The in-process cases of tools/fault_campaign.py, one generator per kind of fault, each
a list of :class:`~campaign_workspace.Case` made from the workspace's own files (so that a
new file in a store is a new case without an edit here)."""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Callable
from pathlib import Path

from campaign_workspace import SEGMENT, SMALL, Case, copy_dataset, data_files, remove_case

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
    chunk = next(f for f in data_files(work / "t") if f.startswith("exposed.zarr/dn/c"))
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
    for rel in data_files(work / "d"):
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
                              cleanup=remove_case))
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
                              allowed=outputs, prepare=prepare, cleanup=remove_case))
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
                                  prepare=copy_dataset if name == "expose" else None,
                                  cleanup=remove_case))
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
                              allowed=("case",), prepare=prepare, cleanup=remove_case))
    return cases
