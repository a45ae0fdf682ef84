"""``microvib campaign``: the loop on a machine (:class:`~microvib.loop.ClosedLoop`), every drive and measurement
kept as files.

Edge module: the loop is the library's; this writes what it does as it does it, so that a campaign that
fails partway keeps every play it paid for:

* ``excitation.csv``, ``excitation_measured.csv``, ``frf.npz`` (the identification; with ``data_format="npy"``
  the drives and measurements are ``.npy`` files, 40 % of the size, here and below);
* ``calibrated.toml`` and ``calibrated.json`` (the fit, with its verdict; written even when it is not
  trusted, to be looked at);
* ``drive_K.csv`` and ``measured_K.csv`` for each play K, written together once the play has come back;
* ``summary.json`` and ``report.html`` at the end. Neither holds the wall time, so the same campaign gives
  the same bytes;
* ``campaign.json``, from the start: what campaign the folder holds and whether it finished.

A folder that holds an unfinished campaign (it failed, or was interrupted) is taken up again by the same
campaign (:class:`CampaignFolder`): the loop runs from the start, and each play whose drive is the one kept
from before gives back the measurement kept with it instead of being played again; what the new run does
not write of the old one's is removed at the end.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np

from .files.model_file import LoadedModel, model_file_text

from .files.rig_file import model_rig
from .files import atomic_output, drive_columns, write_columns, write_json, write_text
from .loop.closed_loop import NOISE_MARGIN, ClosedLoop, LoopSettings, _needed_duration  # noqa: F401  (documented here)
from .loop.random_control import RandomSettings
from .disturbance.order_tracking import compare_run_up
from .machine.rig_player import RigPlayer  # noqa: F401  (the campaign's player of the virtual rig, importable from here)
from .disturbance.spectral_target import SpectralTarget
from .disturbance.targets import CHANNELS
from .errors import RequestError, LimitError
from .disturbance.wheel import RPM

#: The campaign's settings are the loop's.
CampaignSettings = LoopSettings
#: The speed step of a run-up's order tracking in the report [rpm].
ORDER_SPEED_STEP_RPM = 50.0
WRENCH_COLUMNS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")


MARKER = "campaign.json"


class CampaignFolder:
    """A campaign's folder: new, empty, or an unfinished campaign's own (taken up again).

    Refuses, before anything is made, a path that is a file or lies below one, and a folder that holds
    anything else. :meth:`start` writes the marker; :meth:`replay` gives back a kept play's measurement;
    :meth:`finish` marks it done and removes what the run did not write again.
    """

    def __init__(self, path):
        from .errors import MicrovibError
        self.path = Path(path)
        self.suffix = ".csv"          #: the drives' and measurements' file kind: ".csv" or ".npy"
        for parent in [self.path] + list(self.path.parents):
            if parent.exists() and not parent.is_dir():
                raise MicrovibError(f"--out {self.path}: {parent} is a file, not a folder")
        self.previous = None
        if self.path.is_dir() and any(self.path.iterdir()):
            marker = self.path / MARKER
            state = None
            if marker.is_file():
                try:
                    state = json.loads(marker.read_text())
                except (ValueError, OSError, UnicodeDecodeError):
                    state = None
            if not isinstance(state, dict) or state.get("kind") != "microvib campaign folder":
                raise MicrovibError(f"--out {self.path}: must be a new or empty folder, or an unfinished "
                                    "campaign's (a campaign's files are not overwritten)")
            if state.get("state") == "done":
                raise MicrovibError(f"--out {self.path}: holds a finished campaign; choose another folder")
            self.previous = state
        self.written: list[str] = []
        self.made = False
        self.live = False                   # once a play was made anew, no later one is taken from before
        self.columns: tuple = ()            # the drive files' columns (the design's drive kind)

    def start(self, identity: dict) -> None:
        """Make the folder and mark it as this campaign's (refusing another campaign's leftovers)."""
        from .errors import MicrovibError
        if self.previous is not None and self.previous.get("identity") != identity:
            raise MicrovibError(f"--out {self.path}: holds an unfinished campaign of another design, target or "
                                "settings; choose another folder, or give the options it was started with")
        self.identity = identity
        self.made = not self.path.exists()
        self.path.mkdir(parents=True, exist_ok=True)
        self._mark("running")

    def _mark(self, state: str, reason: str | None = None) -> None:
        files = sorted(set(self.written) | set((self.previous or {}).get("files", [])))
        write_json(self.path / MARKER, {"kind": "microvib campaign folder", "state": state, "reason": reason,
                                        "identity": self.identity, "files": files})

    def wrote(self, name: str) -> None:
        self.written.append(name)
        self._mark("running")

    def replay(self, drive_name: str, measured_name: str, time, drive):
        """The measurement kept from before for this drive, or None (then the play is made, and all after)."""
        from .files import read_wrench
        from .files.series import read_time_series
        if self.previous is None or self.live:
            return None
        d, m = self.path / drive_name, self.path / measured_name
        try:
            if d.is_file() and m.is_file():
                kept_time, kept_drive = read_time_series(d, self.columns)
                measured_time, measured = read_wrench(m)
                if (kept_drive.shape == np.shape(drive) and np.array_equal(kept_drive, drive)
                        and np.array_equal(kept_time, time) and np.array_equal(measured_time, time)):
                    return measured
        except Exception:  # noqa: BLE001 - a kept file that cannot be read is played again
            pass
        self.live = True
        return None

    def kept(self) -> str:
        """What measured plays the folder holds now, in words ("" when none)."""
        names = set(self.written) | (set((self.previous or {}).get("files", [])) if self.previous else set())
        plays = sorted(int(n.split("_")[1].split(".")[0]) for n in names
                       if n.startswith("measured_") and (self.path / n).is_file())
        name = f"excitation_measured{self.suffix}"
        excitation = name in names and (self.path / name).is_file()
        told = ([] if not plays else [f"play {plays[0]}'s measurement"] if len(plays) == 1 else
                [f"the measurements of plays {', '.join(map(str, plays[:-1]))} and {plays[-1]}"])
        parts = (["the excitation's measurement"] if excitation else []) + told
        return " and ".join(parts)

    def fail(self, reason: str) -> None:
        """Mark the campaign as stopped short (it can be taken up again); where it has measured nothing, take
        back what it made (the marker, and the folder if it made it)."""
        if not (self.path / MARKER).is_file():
            return
        if not self.kept():
            if self.previous is None:
                (self.path / MARKER).unlink()
                with contextlib.suppress(OSError):
                    if self.made:
                        self.path.rmdir()
            return
        self._mark("failed", reason)

    def finish(self) -> None:
        """Mark the campaign done; remove the files of the run before that this one did not write again."""
        for name in set((self.previous or {}).get("files", [])) - set(self.written):
            with contextlib.suppress(FileNotFoundError):
                (self.path / name).unlink()
        self.previous = None
        self._mark("done")


class _Replaying:
    """A player that gives back a kept play's measurement where the folder has it for the same drive."""

    def __init__(self, player, folder: CampaignFolder, progress=None):
        self.player, self.folder, self.count = player, folder, 0
        self._replayed = False
        self.progress = progress or (lambda message: None)

    def _reused(self, names) -> None:
        self.progress(f"  its measurement is the folder's from before ({names[1]}): not played again")

    @property
    def last_clipped(self) -> int:
        """What the player clipped of the last play (nothing, where the folder gave it back)."""
        return 0 if self._replayed else int(getattr(self.player, "last_clipped", 0) or 0)

    @property
    def declared_limits(self):
        return getattr(self.player, "declared_limits", None)

    @property
    def stream(self):
        """The player's own streaming (:meth:`~microvib.machine.rig.VirtualRig.stream`), where it has one: a
        streamed play (a random test's) is played again when a campaign goes on, never replayed from the folder."""
        if not hasattr(self.player, "stream"):
            raise AttributeError("stream")

        def stream(blocks):
            self.count += 1
            self._replayed = False
            return self.player.stream(blocks)
        return stream

    @property
    def open_stream(self):
        """The streaming player's sessions (:class:`~microvib.files.stream_player.StreamCommandPlayer`), where it
        streams: each is a play made anew (:meth:`kept` first gives back one the folder holds)."""
        if not hasattr(self.player, "open_stream"):
            raise AttributeError("open_stream")

        def open_stream(**kwargs):
            self.count += 1
            self._replayed = False
            return self.player.open_stream(**kwargs)
        return open_stream

    @property
    def lead(self) -> int:
        return int(getattr(self.player, "lead", 1))

    def _names(self) -> tuple[str, str]:
        x = self.folder.suffix
        return ((f"excitation{x}", f"excitation_measured{x}") if self.count == 0
                else (f"drive_{self.count}{x}", f"measured_{self.count}{x}"))

    def kept(self, time, drive):
        """The measurement the folder keeps for this play's drive, or None (then it is played)."""
        names = self._names()
        measured = self.folder.replay(*names, time, drive)
        if measured is not None:
            self.count += 1
            self._replayed = True
            self._reused(names)
        return measured

    def play(self, time, drive):
        names = self._names()
        self.count += 1
        kept = self.folder.replay(*names, time, drive)
        self._replayed = kept is not None
        if kept is not None:
            self._reused(names)
        return kept if kept is not None else self.player.play(time, drive)


class _Files:
    """The loop's observer that writes each result into the folder as it arrives."""

    def __init__(self, folder: CampaignFolder, design: LoadedModel, chain_table: dict | None):
        self.folder, self.out, self.design, self.chain_table = folder, folder.path, design, chain_table
        self.columns = drive_columns(design.simulator)

    def _columns(self, name, columns, time, values):
        write_columns(self.out / name, columns, time, values)
        self.folder.wrote(name)

    def playing(self, index, kind, time, drive) -> None:
        pass

    def excitation(self, excitation) -> None:
        x = self.folder.suffix
        self._columns(f"excitation{x}", self.columns, excitation.time, excitation.drive)
        self._columns(f"excitation_measured{x}", WRENCH_COLUMNS, excitation.time, excitation.measured)

    def identified(self, frf) -> None:
        with atomic_output(self.out / "frf.npz", "wb") as fh:
            np.savez(fh, **frf.as_arrays())
        self.folder.wrote("frf.npz")

    def calibrated(self, cal, trusted) -> None:
        chain = cal.measurement_table(self.chain_table or {}) or None    # the fitted chain, declared or not
        verdict = "\n".join(cal.verdict().splitlines())
        write_text(self.out / "calibrated.toml", model_file_text(
            cal.model, f"{self.design.source} calibrated by microvib campaign\n{verdict}", chain, cal.path))
        write_json(self.out / "calibrated.json", {**cal.summary(), "trusted": trusted})
        self.folder.wrote("calibrated.toml")
        self.folder.wrote("calibrated.json")

    def played(self, play) -> None:
        x = self.folder.suffix
        self._columns(f"drive_{play.index}{x}", self.columns, play.time, play.drive)
        self._columns(f"measured_{play.index}{x}", WRENCH_COLUMNS, play.time, play.measured)
        comparison = getattr(play, "level_db", None) is not None and play.comparison
        if comparison:                      # a random play: its Welch estimate beside the target at its level
            name = f"spectrum_{play.index}.npz"
            with atomic_output(self.out / name, "wb") as fh:
                np.savez(fh, f=comparison.frequencies, cpsd=comparison.measured, target=comparison.target,
                         dof=comparison.dof)
            self.folder.wrote(name)


def run_campaign(out_dir, design: LoadedModel, player, target, *, chain_table: dict | None = None,
                 settings: LoopSettings = LoopSettings(), priors: dict | None = None, progress=print,
                 data_format: str = "csv", random: RandomSettings | None = None, report: bool = True,
                 limits=None) -> dict:
    """Run the loop; write every drive and measurement, ``summary.json`` and ``report.html`` into ``out_dir``.

    Parameters
    ----------
    design : LoadedModel
        The design; its ``[measurement]`` table, or ``chain_table``, declares the measuring chain, its
        ``[drive]`` table the drive path it assumes (a hold and no delay when it declares none).
    player : Player
    target : ToneTable, SampledTarget, WheelModel or SpectralTarget
        The wrench the measurement should show (a spectral target: a random test, run as ``random`` says).
    progress : callable
        ``progress(message)`` at each step.
    data_format : {"csv", "npy"}
        The drives' and measurements' files: text a spreadsheet reads, or NumPy's binary (8 bytes a value, 40 % of the CSV's size).
    report : bool
        Write ``report.html`` (its figures take some seconds); a script that reads only ``summary.json`` may
        leave it out.
    limits : PlayLimits, optional
        Limits declared beside the design's and the player's (a rig file's): every play is checked against them
        before it is played (:meth:`~microvib.loop.closed_loop.ClosedLoop.check_play`). A target beyond them, or a
        drive that would pass one, is not played: ``summary.json``'s ``refused`` says which leg, which limit and the
        peak.

    Returns
    -------
    dict
        The summary (``summary.json``'s content).
    """
    folder = out_dir if isinstance(out_dir, CampaignFolder) else CampaignFolder(out_dir)
    if data_format not in ("csv", "npy"):
        raise RequestError("data_format", f"must be 'csv' or 'npy', got {data_format!r}")
    folder.suffix = "." + data_format
    out = folder.path
    table = design.values.get("measurement", chain_table or {})
    design_rig = model_rig(design, table)
    settings.check()
    random = random or RandomSettings()
    random.check()
    spectral = isinstance(target, SpectralTarget)
    identity = {"design_sha256": design.sha256, "settings": _jsonable(dataclasses.asdict(settings)),
                "target": _target_identity(target), "chain": _jsonable(table)}
    if spectral:
        identity["random_settings"] = _jsonable(dataclasses.asdict(random))
    folder.start(identity)
    files = _Files(folder, design, table)
    folder.columns = files.columns
    if folder.previous is not None:
        holds = folder.kept()
        progress(f"taking up the unfinished campaign in {out}: it holds {holds or 'no measurement'}; each play "
                 "whose drive is the one kept there gives its measurement back instead of being played again"
                 + (" (a random test's plays are played again)" if spectral else ""))
    loop = ClosedLoop(design_rig, _Replaying(player, folder, progress), target, settings, priors=priors,
                      progress=progress, observer=files, random=random, limits=limits)
    progress(f"limits every play is checked against: {loop.limits.describe()}")
    try:
        result = loop.run()
    except LimitError as exc:              # the target, or the excitation, is beyond what the machine may do
        summary = {"kind": "microvib campaign", "design": design.source, "design_sha256": design.sha256,
                   "settings": dataclasses.asdict(settings), "plays": [], "stopped": f"refused: {exc}",
                   "refused": exc.summary() if hasattr(exc, "summary") else {"reason": str(exc)},
                   "limits": loop.limits.describe(), "best_play": None, "final_drive": None}
        write_json(out / "summary.json", summary)
        folder.wrote("summary.json")
        folder.finish()
        progress(f"refused: {exc}")
        return summary
    s = settings
    x = folder.suffix
    plays = [{"index": p.index, "drive": f"drive_{p.index}{x}", "measured": f"measured_{p.index}{x}", "kind": p.kind,
              "note": getattr(p, "note", ""), "duration_s": float(p.time[-1] - p.time[0]) if p.time.size else 0.0,
              "peak_drive": np.max(np.abs(p.drive), axis=0).tolist() if p.time.size else [0.0] * 6, **p.errors}
             for p in result.plays]
    if spectral:
        for entry, p in zip(plays, result.plays):
            entry.update(level_db=p.level_db, aborted=p.aborted, warnings=p.warnings, clipped=p.clipped.tolist(),
                         loop_seconds=p.seconds, spectrum=f"spectrum_{p.index}.npz" if p.comparison else None)
    best = result.best
    orders = None
    if best is not None and hasattr(target, "speed") and target.speed.duration > 0:
        orders = compare_run_up(target, best.time, best.reference, best.measured, ramp=s.ramp,
                                speed_step=ORDER_SPEED_STEP_RPM * RPM)
    cal = result.calibration
    calibration = cal.summary()
    summary = {
        "kind": "microvib campaign", "design": design.source, "design_sha256": design.sha256,
        "settings": dataclasses.asdict(s),
        "target_kind": "random" if spectral else "tones" if loop.tones else "time series",
        "excitation": f"excitation{x}", "excitation_measured": f"excitation_measured{x}", "frf": "frf.npz",
        "calibrated_model": "calibrated.toml",
        "calibration": {k: v for k, v in calibration.items() if k != "indistinguishable"},
        "calibration_trusted": result.trusted, "calibrations": result.calibrations,
        "indistinguishable_combinations": len(cal.indistinguishable),
        "plays": plays, "stopped": result.stopped, "refused": result.refused, "limits": loop.limits.describe(),
        "warnings": loop.warnings,
        "best_play": best.index if best else None,
        "final_drive": f"drive_{best.index}{x}" if best else None,
        "final_measured": f"measured_{best.index}{x}" if best else None,
        "final_errors": best.comparison.summary() if best and best.comparison is not None else None,
        "final_order_tracking": orders.summary(CHANNELS) if orders is not None else None,
    }
    if spectral:
        summary["random_settings"] = dataclasses.asdict(random)
        summary["target_lines"] = {"first_hz": target.band[0], "last_hz": target.band[1],
                                   "resolution_hz": target.resolution, "rms": target.rms.tolist()}
    write_json(out / "summary.json", summary)
    folder.wrote("summary.json")
    if report:
        from .report import campaign_report
        write_text(out / "report.html", campaign_report(summary, result, design_rig, s.sample_rate,
                                                        design.simulator, orders))
        folder.wrote("report.html")
    folder.finish()
    progress(f"wrote {out / 'summary.json'}" + (f" and {out / 'report.html'}" if report else ""))
    return summary


def _jsonable(value):
    """``value`` with arrays as lists and tuples as lists (what JSON gives back)."""
    return json.loads(json.dumps(value, default=lambda v: np.asarray(v).tolist()))


def _target_identity(target) -> str:
    """A fingerprint of the target's content: its wrench at a fixed grid of times, hashed."""
    if isinstance(target, SpectralTarget):
        return hashlib.sha256(np.ascontiguousarray(target.frequencies).tobytes()
                              + np.ascontiguousarray(target.cpsd).tobytes()).hexdigest()
    t = np.linspace(0.0, 1.0, 257)
    return hashlib.sha256(np.ascontiguousarray(np.asarray(target.wrench(t), dtype=float)).tobytes()).hexdigest()
