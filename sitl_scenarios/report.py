"""Write a flight's report directory atomically: metrics.json, trajectory.csv, PNG plots, and its manifest.

A report never deletes a file it did not write: it goes into a directory that does not exist, an
empty one, or one holding an earlier report whose manifest (:data:`MANIFEST`) lists every entry;
anything else is refused before the flight (:func:`check_out_dir`, exit status 2).
"""

from __future__ import annotations

import csv
import json
import logging
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

from onboard.errors import ConfigError, UavfError
from onboard.mission.schema import Scenario
from sitl_scenarios.fasttime.simulator import SimResult

__all__ = ["check_out_dir", "write_report", "write_report_files", "ReportStaging", "ReportWriteError", "MANIFEST"]

_log = logging.getLogger(__name__)

#: The manifest every report directory holds: the files (and directories) the report wrote.  Only a
#: directory whose every entry it lists is replaced by a later report, and only those entries are deleted.
MANIFEST = "uavf-report.json"
_MANIFEST_FORMAT = 1

AXES = ("east", "north", "up")


class ReportWriteError(UavfError):
    """The report could not be written after the flight (disk full, directory removed meanwhile)."""

    exit_status = 1


def _refuse(out_dir: Path, message: str) -> ConfigError:
    return ConfigError(str(out_dir), "--out", message)


def _listing(root: Path) -> tuple[list[str], list[str]]:
    """(files, directories) under ``root``, relative POSIX paths, sorted; symlinks count as files."""
    files: list[str] = []
    dirs: list[str] = []
    for here, dnames, fnames in os.walk(root):
        rel = Path(here).relative_to(root)
        for d in list(dnames):
            if (Path(here) / d).is_symlink():
                fnames.append(d)
                dnames.remove(d)
            else:
                dirs.append((rel / d).as_posix())
        files += [(rel / f).as_posix() for f in fnames]
    return sorted(files), sorted(dirs)


def _owned_entries(out_dir: Path) -> tuple[list[str], list[str]]:
    """The files and directories of an existing report ``out_dir``; ConfigError if it holds anything else."""
    files, dirs = _listing(out_dir)
    if not files and not dirs:
        return [], []
    manifest = out_dir / MANIFEST
    if not manifest.is_file():
        entries = [e for e in files + dirs if "/" not in e]
        shown = ", ".join(entries[:3]) + (f" and {len(entries) - 3} more" if len(entries) > 3 else "")
        raise _refuse(out_dir, f"holds {shown} but no {MANIFEST}: not a uavf report directory, refusing to write "
                               "into it (choose another --out, or empty it)")
    try:
        doc = json.loads(manifest.read_text(encoding="utf-8"))
        listed_files = {str(f) for f in doc["files"]}
        listed_dirs = {str(d) for d in doc.get("dirs", [])}
    except (OSError, ValueError, KeyError, TypeError):
        raise _refuse(out_dir, f"unreadable {MANIFEST}: refusing to replace this directory") from None
    foreign = [f for f in files if f != MANIFEST and f not in listed_files] + [d for d in dirs if d not in listed_dirs]
    if foreign:
        raise _refuse(out_dir, f"holds {foreign[0]}" + (f" and {len(foreign) - 1} more" if len(foreign) > 1 else "")
                               + ", which no uavf report wrote; refusing to replace it (move it away or choose another --out)")
    return files, dirs


def _absolute(path: Path) -> Path:
    """``path`` made absolute and normalised (``.``, ``..``), without resolving symlinks."""
    return Path(os.path.abspath(path))


def _nearest_existing(path: Path) -> Path:
    p = path
    while not p.exists() and not p.is_symlink():
        if p.parent == p:
            break
        p = p.parent
    return p


def check_out_dir(out_dir: Path) -> None:
    """Check, before anything runs, that a report can be written to ``out_dir``.

    ``out_dir`` must not exist, be empty, or be a report this program wrote (every entry in its
    manifest); its nearest existing ancestor must be a directory in which we can create one.
    Raises :class:`onboard.errors.ConfigError` (exit status 2) naming ``--out`` otherwise; writes nothing.
    """
    given, out_dir = Path(out_dir), _absolute(out_dir)
    if out_dir.exists() or out_dir.is_symlink():
        if not out_dir.is_dir():
            raise _refuse(given, "exists and is not a directory")
        try:
            _owned_entries(out_dir)
        except OSError as exc:
            raise _refuse(given, f"cannot read: {exc.strerror or exc}") from None
    if out_dir.parent == out_dir:
        raise _refuse(given, "cannot be the root directory")
    base = _nearest_existing(out_dir.parent)
    if not base.is_dir():
        raise _refuse(given, f"{base} is not a directory")
    try:  # the only reliable test (root, read-only mounts, /proc): create and remove a directory there
        probe = tempfile.mkdtemp(prefix=".uavf-probe-", dir=base)
        Path(probe, "probe").write_bytes(b"")
        shutil.rmtree(probe)
    except OSError as exc:
        raise _refuse(given, f"cannot write in {base}: {exc.strerror or exc}") from None


class ReportStaging:
    """A staging directory beside ``out_dir`` that becomes the report in one rename.

    Create it after :func:`check_out_dir`; write every report file under :attr:`path`; then
    :meth:`commit` writes the manifest and moves the staging directory into place (an earlier report
    there is replaced, deleting only the entries its manifest lists), or :meth:`discard` removes it.
    """

    def __init__(self, out_dir: Path, tag: str = "") -> None:
        check_out_dir(Path(out_dir))
        self.out_dir = _absolute(out_dir)
        try:
            self.out_dir.parent.mkdir(parents=True, exist_ok=True)
            #: The staging directory (absolute: child processes read paths relative to their config files).
            self.path = Path(tempfile.mkdtemp(prefix=f".{self.out_dir.name}.{tag}", dir=self.out_dir.parent)).resolve()
        except OSError as exc:
            raise _refuse(Path(out_dir), f"cannot write: {exc.strerror or exc}") from None

    def discard(self) -> None:
        """Remove the staging directory (everything in it is ours)."""
        shutil.rmtree(self.path, ignore_errors=True)

    def commit(self) -> list[Path]:
        """Write the manifest and put the report in place; returns the report's entries."""
        out = self.out_dir
        try:
            files, dirs = _listing(self.path)
            (self.path / MANIFEST).write_text(json.dumps(
                {"format": _MANIFEST_FORMAT, "written_by": "uavf", "files": [f for f in files if f != MANIFEST],
                 "dirs": dirs}, indent=1) + "\n")
            old: Path | None = None
            owned_files: list[str] = []
            owned_dirs: list[str] = []
            if out.exists():
                owned_files, owned_dirs = _owned_entries(out)  # again: something may have appeared meanwhile
                old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
                os.replace(out, old)  # onto an empty directory: allowed
            os.replace(self.path, out)
        except ConfigError as exc:  # the directory changed during the flight: keep the new report where it is
            raise ReportWriteError(f"{exc}; the new report is left in {self.path}") from None
        except OSError as exc:
            raise ReportWriteError(f"{out}: cannot put the report in place ({exc.strerror or exc}); "
                                   f"it is left in {self.path}") from None
        if old is not None:
            _remove_owned(old, owned_files, owned_dirs)
        return sorted(out.iterdir())


def _remove_owned(root: Path, files: list[str], dirs: list[str]) -> None:
    """Delete exactly the listed entries of a replaced report, then ``root`` if that leaves it empty."""
    for f in files:
        try:
            (root / f).unlink()
        except FileNotFoundError:
            pass
        except OSError as exc:
            _log.warning("cannot remove %s of the replaced report: %s", root / f, exc)
    for d in sorted(dirs, key=lambda x: x.count("/"), reverse=True) + ["."]:
        try:
            (root / d).rmdir()
        except OSError:
            _log.warning("kept %s: it holds files the replaced report did not write", root / d)
            return


def _write_csv(path: Path, scenario: Scenario, r: SimResult) -> None:
    dim = scenario.dimension
    ax = AXES[:dim]
    header = ["t_s", "uav"] + [f"{a}_m" for a in ax] + [f"vel_{a}_m_s" for a in ax] + [f"acc_{a}_m_s2" for a in ax]
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for k, t in enumerate(r.t_s):
            for i, v in enumerate(scenario.vehicles):
                w.writerow(
                    [f"{t:.2f}", v.id]
                    + [f"{x:.4f}" for x in r.position_m[k, i]]
                    + [f"{x:.4f}" for x in r.velocity_m_s[k, i]]
                    + [f"{x:.5f}" for x in r.accel_m_s2[k, i]]
                )


def write_report_files(
    directory: Path, scenario: Scenario, result: SimResult, metrics: dict[str, Any], *, plots: bool = True
) -> None:
    """Write metrics.json, trajectory.csv and (``plots``) the PNG plots into ``directory``."""
    (directory / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    _write_csv(directory / "trajectory.csv", scenario, result)
    if plots:
        from sitl_scenarios.plots import write_plots

        write_plots(scenario, result, directory)


def write_report(
    out_dir: Path, scenario: Scenario, result: SimResult, metrics: dict[str, Any], *, plots: bool = True,
    extra_json: dict[str, Any] | None = None,
) -> list[Path]:
    """Write every report file (plus ``extra_json``: file name -> document) and move the report into place."""
    staging = ReportStaging(Path(out_dir))
    try:
        try:
            write_report_files(staging.path, scenario, result, metrics, plots=plots)
            for name, doc in (extra_json or {}).items():
                (staging.path / name).write_text(json.dumps(doc, indent=2) + "\n")
        except OSError as exc:
            raise ReportWriteError(f"{out_dir}: cannot write the report: {exc.strerror or exc}") from None
    except BaseException:
        staging.discard()
        raise
    return staging.commit()
