"""The owner of a run directory: :class:`Dataset` creates, opens, checks and commits it.

Layout (layout version :data:`~sunstrip.datasets.models.SCHEMA_VERSION`)::

    DIR/manifest.json     the render's record (models.Manifest)
    DIR/frames.exr        irradiance frames (datasets.frames)
    DIR/exposed.zarr/     DN and flags, the exposure record as attributes (datasets.exposure)
    DIR/.partial-<hash>/  the render's finished batches while it runs (datasets.resume)
    DIR/.lock             the directory's lock (datasets.lock)
    DIR/.commit.json      a commit in progress (datasets.journal)

A writer (render, expose) holds the directory's exclusive lock from open to close; a reader
holds it shared. Opening replays an interrupted commit and removes stale temporaries.
"""

from __future__ import annotations

import contextlib
import functools
import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sunstrip.datasets import frames as frames_file
from sunstrip.datasets.files import (
    TEMP_SUFFIX,
    DatasetError,
    json_text,
    read_json,
    remove_path,
    remove_stale_temps,
    temp_path,
    write_durable,
)
from sunstrip.datasets.journal import JOURNAL_NAME, TRASH_PREFIX, commit, empty_trash, replay
from sunstrip.datasets.lock import LOCK_NAME, DirLock, writer_note
from sunstrip.datasets.models import (
    IRRADIANCE_UNITS,
    Manifest,
    irradiance_channels,
    parse_manifest,
)
from sunstrip.datasets.resume import PARTIAL_PREFIX, ResumeArea

if TYPE_CHECKING:
    from sunstrip.datasets.exposure import ExposureReader

MANIFEST = "manifest.json"
FRAMES = "frames.exr"
EXPOSED = "exposed.zarr"
LEGACY_EXPOSED = "exposed.exr"
"""The exposure file of layout 1 (a hand-written two-part OpenEXR file): refused."""
UNITS_NOTE = (f"irradiance (x channel), irradiance_y (y channel of a two-axis head): "
              f"pixel-averaged spectral irradiance on the CCD in {IRRADIANCE_UNITS}; rows: "
              "frames in manifest stage_angle_deg / cross_angle_deg order; columns: pixel")
#: Outputs the jobs write into the directory under these names: made from the frames ...
FRAMES_DERIVED = ("strips.png", "strips_y.png", "coupling.json", "coupling.png")
#: ... and from the exposure (or the frames when there is none). A new render removes
#: both kinds when it commits, a new exposure the second.
EXPOSURE_DERIVED = ("exposed.png", "exposed_y.png", "ptc.png", "cal.json", "angles.csv",
                    "angles.parquet")
#: A run directory's own files (every hidden name in it is its own too: the lock, a
#: commit's journal, temporaries, the render's resume area).
OWN_FILES = (MANIFEST, FRAMES, EXPOSED, LEGACY_EXPOSED)


def _needs_tidy(path: Path) -> bool:
    try:
        names = os.listdir(path)
    except OSError:
        return False
    return any(n == JOURNAL_NAME or n.startswith(TRASH_PREFIX)
               or (n.startswith(".") and n.endswith(TEMP_SUFFIX)) for n in names)


def _tidy(path: Path, lock: DirLock) -> None:
    """Finish an interrupted commit and remove stale temporaries, under the exclusive
    lock (a reader takes it for the moment if no one else holds the directory)."""
    if not _needs_tidy(path):
        return
    was_shared = not lock.exclusive
    if lock.exclusive or lock.try_exclusive():
        replay(path)
        remove_stale_temps(path, all_owners=True)
        empty_trash(path)
        if was_shared:
            lock.share()
    elif (path / JOURNAL_NAME).exists():
        raise DatasetError(f"{path}: an interrupted commit waits to be finished, which "
                           "needs the directory alone; try again when its readers are done")


def _load_manifest(path: Path) -> tuple[Manifest, bool]:
    file = path / MANIFEST
    if not file.exists():
        raise DatasetError(f"{file}: missing (is {path} a render output?)")
    manifest, legacy = parse_manifest(read_json(file), file)
    frames = path / FRAMES
    if legacy and manifest.frames_crc32 is None and frames.is_file():
        try:  # layout 1 recorded no CRC-32: frames.exr as found, so that expose records it
            crc = frames_file.file_crc32(frames)
        except OSError as exc:
            raise DatasetError(f"{frames}: cannot read ({exc.strerror or exc})") from exc
        manifest = manifest.model_copy(update={"frames_crc32": crc})
    return manifest, legacy


class Dataset:
    """An open run directory.

    Use :meth:`open` to read or expose a rendered directory and :meth:`for_render` to
    render one; close it (or use it as a context manager) to release its lock.

    Attributes
    ----------
    path : Path
    manifest : Manifest or None (None only for a render's directory not yet rendered)
    legacy : bool
        The manifest is of layout 1 (it is rewritten by the next expose).
    """

    def __init__(self, path: Path, lock: DirLock, manifest: Manifest | None, legacy: bool):
        self.path = path
        self.lock = lock
        self.manifest = manifest
        self.legacy = legacy
        self._exposure: ExposureReader | None = None
        self._frames: dict[str, np.ndarray] | None = None

    # --- opening -------------------------------------------------------------------

    @classmethod
    def open(cls, path: str | os.PathLike[str], *, job: str = "reader",
             write: bool = False) -> Dataset:
        """Open a rendered run directory (a reader; ``write``: the writer, e.g. expose).

        Raises
        ------
        DatasetError
            No such directory or manifest, a malformed manifest, or the directory is
            locked by a writer (by anyone, for ``write``).
        """
        path = Path(path)
        if not path.is_dir():
            raise DatasetError(f"{path / MANIFEST}: missing (is {path} a render output?)")
        lock = DirLock(path, job, exclusive=write)
        try:
            _tidy(path, lock)
            manifest, legacy = _load_manifest(path)
        except BaseException:
            lock.release()
            raise
        return cls(path, lock, manifest, legacy)

    @classmethod
    def for_render(cls, path: str | os.PathLike[str], config_hash: str, *,
                   force: bool = False) -> Dataset:
        """Open (creating it) the directory a render of configuration ``config_hash``
        writes, as its writer.

        Raises
        ------
        DatasetError
            The directory holds a dataset of another configuration, or a malformed one,
            and ``force`` is not set; or another job holds it.
        """
        path = Path(path)
        guard_output_dir(path, "render")
        try:
            path.mkdir(parents=True, exist_ok=True)
        except FileExistsError as err:
            raise DatasetError(f"{path}: exists and is not a directory") from err
        lock = DirLock(path, "render", exclusive=True)
        try:
            _tidy(path, lock)
            manifest, legacy = None, False
            if (path / MANIFEST).exists():
                try:
                    manifest, legacy = _load_manifest(path)
                except DatasetError as exc:
                    if not force:
                        raise DatasetError(f"{exc}; pass --force to replace it") from exc
            if manifest is not None and manifest.config_hash != config_hash and not force:
                raise DatasetError(f"{path}: holds a dataset of another configuration (hash "
                                   f"{manifest.config_hash[:12]}); pass --force to replace it")
        except BaseException:
            lock.release()
            raise
        return cls(path, lock, manifest, legacy)

    def close(self) -> None:
        """Release the lock (idempotent); the arrays read stay valid."""
        self.lock.release()

    def __enter__(self) -> Dataset:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- paths ---------------------------------------------------------------------

    @property
    def manifest_path(self) -> Path:
        return self.path / MANIFEST

    @property
    def frames_path(self) -> Path:
        return self.path / FRAMES

    @property
    def exposure_path(self) -> Path:
        return self.path / EXPOSED

    def check_output(self, path: str | os.PathLike[str], option: str) -> None:
        """Refuse an output path that resolves into the dataset's own files, or into
        another run directory (:func:`guard_outputs`, this dataset the writer's input).

        Raises
        ------
        DatasetError
            ``<option>: <path> is this dataset's <file>; write the output elsewhere``.
        """
        guard_outputs([path], option=option, datasets=[self.path])

    # --- frames ----------------------------------------------------------------------

    def frames(self) -> dict[str, np.ndarray]:
        """The irradiance frames, checked: channel name -> (n_frames, n_pixels) float32.

        Raises
        ------
        DatasetError
            frames.exr is missing, damaged or not the manifest's.
        """
        if self._frames is None:
            m = self._require_manifest()
            self._frames = frames_file.read_frames(
                self.frames_path, names=irradiance_channels(m.resolved_scene),
                n_frames=m.n_frames, n_pixels=m.n_pixels,
                attributes=frame_attributes(m.config_hash, m.resolved_scene.name),
                crc32=m.frames_crc32)
        return self._frames

    def frame_rows(self) -> tuple[frames_file.Checksum, functools.partial]:
        """For a job that reads frames.exr in row ranges (expose's workers): check the
        header now and the CRC-32 in the background, and give a factory of
        :class:`~sunstrip.datasets.frames.FrameRows` to call in each reading process.
        Call ``checksum.verify()`` before trusting what was read.

        Raises
        ------
        DatasetError
            frames.exr is missing, or its header damaged or not the manifest's.
        """
        m = self._require_manifest()
        checksum = frames_file.check_frames(
            self.frames_path, names=irradiance_channels(m.resolved_scene),
            n_frames=m.n_frames, n_pixels=m.n_pixels,
            attributes=frame_attributes(m.config_hash, m.resolved_scene.name),
            crc32=m.frames_crc32)
        return checksum, functools.partial(frames_file.FrameRows, self.frames_path,
                                           m.n_frames, m.n_pixels)

    def _require_manifest(self) -> Manifest:
        if self.manifest is None:
            raise DatasetError(f"{self.manifest_path}: missing (is {self.path} a render "
                               "output?)")
        return self.manifest

    def resume_area(self, config_hash: str, slices: list[slice], shape: tuple[int, ...]
                    ) -> ResumeArea:
        """The render's resume area for ``config_hash`` (a writer's)."""
        return ResumeArea(self.path / f"{PARTIAL_PREFIX}{config_hash[:12]}", slices, shape)

    def commit_render(self, channels: dict[str, np.ndarray], manifest: dict) -> Manifest:
        """Write frames.exr and manifest.json together; remove the exposure and the derived
        outputs of the frames they replace (:data:`FRAMES_DERIVED`,
        :data:`EXPOSURE_DERIVED`).

        Parameters
        ----------
        channels : channel name -> (n_frames, n_pixels) float32
        manifest : the manifest's fields but ``frames_crc32`` and ``non_finite_pixels``

        Returns
        -------
        Manifest
            As written.
        """
        tmp_frames, tmp_manifest = temp_path(self.frames_path), temp_path(self.manifest_path)
        attributes = frame_attributes(manifest["config_hash"], manifest["scene"]["name"])
        try:
            crc = frames_file.write_frames(tmp_frames, channels, attributes)
            bad = sum(int(np.count_nonzero(~np.isfinite(a))) for a in channels.values())
            m = parse_manifest(manifest | {"frames_crc32": crc, "non_finite_pixels": bad},
                               self.manifest_path)[0]
            write_durable(tmp_manifest, (json_text(m.to_dict()) + "\n").encode("ascii"))
            removed = [self.exposure_path, self.path / LEGACY_EXPOSED,
                       *(self.path / n for n in FRAMES_DERIVED + EXPOSURE_DERIVED)]
            commit(self.path, [(tmp_frames, self.frames_path),
                               (tmp_manifest, self.manifest_path)],
                   [p for p in removed if os.path.lexists(p)])
        finally:
            remove_path(tmp_frames)
            remove_path(tmp_manifest)
        self.manifest, self.legacy, self._frames, self._exposure = m, False, None, None
        return m

    # --- exposure --------------------------------------------------------------------

    def exposure(self) -> ExposureReader | None:
        """The exposure, checked against the manifest, or None when not exposed.

        Raises
        ------
        DatasetError
            The exposure is of the old layout (``exposed.exr``), malformed, damaged, or
            made from other frames.
        """
        legacy = self.path / LEGACY_EXPOSED
        if legacy.exists():
            raise DatasetError(f"{legacy}: an exposure of the old layout (one OpenEXR file); "
                               f"run `sunstrip expose {self.path}` again to write {EXPOSED}")
        if self._exposure is None and self.exposure_path.exists():
            from sunstrip.datasets.exposure import ExposureReader  # zarr: only when exposed

            reader = ExposureReader(self.exposure_path)
            m, r = self._require_manifest(), reader.record
            if (r.config_hash, r.frames_crc32) != (m.config_hash, m.frames_crc32):
                raise DatasetError(f"{self.exposure_path}: exposes other frames (config hash "
                                   f"{r.config_hash[:12]}, the manifest's "
                                   f"{m.config_hash[:12]}); run `sunstrip expose` again")
            if (r.n_frames, r.n_pixels) != (m.n_frames, m.n_pixels) or \
                    len(r.channels) != len(irradiance_channels(m.resolved_scene)):
                raise DatasetError(f"{self.exposure_path}: {r.n_frames} frames x "
                                   f"{r.n_pixels} pixels x {r.channels}, not the manifest's")
            self._exposure = reader
        return self._exposure

    def exposure_temp(self) -> Path:
        """A temporary store path for a new exposure (a writer's)."""
        if not self.lock.exclusive:
            raise RuntimeError("exposure_temp needs the writer's lock")
        return temp_path(self.exposure_path)

    def commit_exposure(self, store: Path) -> None:
        """Put a finished store in place of the exposure; remove the derived outputs of
        the old one (:data:`EXPOSURE_DERIVED`) and an exposure of the old layout. A
        manifest of the old layout is rewritten in the current one in the same commit."""
        replace = [(store, self.exposure_path)]
        tmp_manifest = None
        if self.legacy:
            tmp_manifest = temp_path(self.manifest_path)
            write_durable(tmp_manifest,
                          (json_text(self.manifest.to_dict()) + "\n").encode("ascii"))
            replace.append((tmp_manifest, self.manifest_path))
        removed = [self.path / LEGACY_EXPOSED, *(self.path / n for n in EXPOSURE_DERIVED)]
        try:
            commit(self.path, replace, [p for p in removed if os.path.lexists(p)])
        finally:
            if tmp_manifest is not None:
                remove_path(tmp_manifest)
        self.legacy, self._exposure = False, None


def frame_attributes(config_hash: str, scene_name: str) -> dict[str, str]:
    """frames.exr's ``sunstrip_*`` attributes."""
    return {"sunstrip_config_hash": config_hash, "sunstrip_units": UNITS_NOTE,
            "sunstrip_scene": scene_name}


def rendered_hash(path: str | os.PathLike[str]) -> str | None:
    """The config hash of a complete, readable dataset in ``path``, else None."""
    try:
        with Dataset.open(path) as ds:
            ds.frames()
            return ds.manifest.config_hash
    except DatasetError:
        return None


# --- outputs -------------------------------------------------------------------------

PathLike = str | os.PathLike[str]


def is_run_dir(path: PathLike) -> bool:
    """Whether ``path`` is a run directory: a directory with a manifest.json or a .lock,
    and beside it one of a dataset's files (frames.exr, exposed.zarr, a commit's journal,
    a render's resume area) or a manifest that says it is sunstrip's. A damaged dataset
    is one too; a .lock alone is not (other tools use the name: pytest's temporary
    directories have one)."""
    def has(name: str) -> bool:
        return os.path.lexists(os.path.join(path, name))

    manifest, lock = has(MANIFEST), has(LOCK_NAME)
    if not (manifest or lock) or not os.path.isdir(path):
        return False
    if any(has(name) for name in (FRAMES, EXPOSED, LEGACY_EXPOSED, JOURNAL_NAME)):
        return True
    if lock:
        with contextlib.suppress(OSError):
            if any(n.startswith(PARTIAL_PREFIX) for n in os.listdir(path)):
                return True
    if manifest:
        with contextlib.suppress(OSError):  # never blocks: a FIFO is not opened
            file = os.path.join(path, MANIFEST)
            if os.path.isfile(file):
                with open(file, "rb") as f:
                    return b"sunstrip." in f.read(4096)
    return False


def run_dir_of(path: PathLike) -> Path | None:
    """The innermost run directory that holds ``path`` (resolved), or is it; else None."""
    target = Path(os.path.realpath(path))
    for candidate in (target, *target.parents):
        if is_run_dir(candidate):
            return candidate
    return None


def _refusal(path: PathLike, option: str, root: Path, target: Path, own: bool) -> str | None:
    """Why output ``path`` (resolved: ``target``, in run directory ``root``) is refused;
    None when it may be written (a derived output in the writer's own dataset)."""
    elsewhere = "write the output elsewhere"
    if target == root:
        what = "the run directory itself" if own else "a run directory (a dataset)"
        return f"{option}: {path} is {what}; {elsewhere}"
    parts = target.relative_to(root).parts
    first = parts[0]
    given = Path(path)
    if given.parts[-len(parts):] == parts:  # the directory as given (no link below it)
        root = given.parents[len(parts) - 1]
    if own:
        if first.startswith(PARTIAL_PREFIX):
            return f"{option}: {path} is inside the render's resume area"
        if first in OWN_FILES or first in (LOCK_NAME, JOURNAL_NAME):
            return f"{option}: {path} is this dataset's {first}; {elsewhere}"
        if first.startswith("."):
            return f"{option}: {path} is a hidden file of the dataset's; {elsewhere}"
        return None
    what = f"{root}'s {first}" if first in OWN_FILES or first.startswith(".") \
        else f"inside the run directory {root}"
    note = writer_note(root)
    held = f", which is locked by {note}" if note else ""
    return (f"{option}: {path} is {what}, another dataset{held} (a dataset holds only what "
            f"is made from it); {elsewhere}")


def guard_outputs(outputs: Iterable[PathLike], *, option: str = "--out",
                  datasets: Iterable[PathLike] = (),
                  inputs: Iterable[tuple[PathLike, str]] = (),
                  creates_dirs: bool = False) -> None:
    """Refuse, before any work, an output path that would replace data: the one rule of
    every writer (calibrate, reduce, error-model, ...).

    An output is refused when, symbolic links resolved, it is one of ``inputs``; is a run
    directory or one of its own files (:data:`OWN_FILES`, hidden names, anything under
    them: ``exposed.zarr/dn/c.0.0.0``); or lies in a run directory (:func:`run_dir_of`: the
    innermost directory above it that is one: :func:`is_run_dir`) that is not one of the
    writer's ``datasets``. A derived output (``cal.json``, ``angles.csv``) may go into the
    writer's own dataset only, whose lock the writer holds while it writes.

    Parameters
    ----------
    outputs : every file the writer will write
    option : the option that named them, for the message
    datasets : the run directories the writer's outputs are made from
    inputs : (path, what it is) of every other file the writer reads, e.g.
        ``(cal, "the calibration it reads")``
    creates_dirs : the writer makes the outputs' directories; else each must exist (so
        that a missing one is said before the work, not after it)

    Raises
    ------
    DatasetError
        One line naming ``option``, the path and why.
    """
    own = {Path(os.path.realpath(d)) for d in datasets}
    read = [(Path(os.path.realpath(p)), what) for p, what in inputs]
    for path in outputs:
        target = Path(os.path.realpath(path))
        for source, what in read:
            if target == source:
                raise DatasetError(f"{option}: {path} would replace {what}; write it "
                                   "elsewhere")
        root = run_dir_of(target)
        if root is not None:
            reason = _refusal(path, option, root, target, root in own)
            if reason:
                raise DatasetError(reason)
        if not creates_dirs and not target.parent.is_dir():  # said last: data first
            raise DatasetError(f"{option}: {path}: its directory {Path(path).parent} does "
                               "not exist")


#: The results directories of the jobs that write one (``--out DIR``), each known by
#: the files only it writes there: another job's directory is refused, never mixed into.
RESULTS_DIRS = {"reproduce": ("summary.json", "cache"), "trade": ("results.csv", "points"),
                "optimize": ("study.db", "trials.csv"), "mission": ("summary.json", "series.csv")}


def guard_output_dir(path: PathLike, job: str, *, option: str = "--out") -> None:
    """Refuse, before any work, the directory a job writes into when it would mix with
    data: a render's run directory may not lie inside another run directory (a dataset
    holds only what is made from it: ``render --out d/exposed.zarr`` would write into
    d's store); a results directory (``job`` a key of :data:`RESULTS_DIRS`) may be
    neither a run directory nor inside one, nor another job's results directory.

    Raises
    ------
    DatasetError
        One line naming ``option``, the path and why.
    """
    target = Path(os.path.realpath(path))
    root = run_dir_of(target.parent if job == "render" else target)
    if root is not None:
        note = writer_note(root)
        held = f", which is locked by {note}" if note else ""
        what = f"a run directory{held}" if root == target else \
            f"inside the run directory {root}{held} (a dataset holds only what is made from it)"
        raise DatasetError(f"{option}: {path} is {what}; write the output elsewhere")
    if os.path.lexists(target) and not target.is_dir():
        raise DatasetError(f"{option}: {path} exists and is not a directory; give the {job} "
                           "a directory")
    if job == "render" or not target.is_dir():
        return
    for other, marks in RESULTS_DIRS.items():
        if other != job and all((target / m).exists() for m in marks):
            raise DatasetError(f"{option}: {path} holds a {other} output ({', '.join(marks)}); "
                               f"give the {job} a directory of its own")


@contextlib.contextmanager
def output_locks(outputs: Iterable[PathLike], job: str) -> Iterator[None]:
    """Hold a reader's lock on every run directory the outputs go into (a writer's own
    dataset, :func:`guard_outputs`) while they are written, so that no render or expose
    replaces the data they are made from meanwhile.

    Raises
    ------
    DatasetError
        A writer holds one of the directories (naming it).
    """
    roots = sorted({r for p in outputs if (r := run_dir_of(p)) is not None})
    with contextlib.ExitStack() as stack:
        for root in roots:
            stack.enter_context(DirLock(root, job, exclusive=False))
        yield
