"""l1fmu: L1 adaptive and BLF back-stepping controllers, ROV and single-link plants as FMI 2.0
co-simulation FMUs, and a co-simulation master for them.

Mistakes of the user (bad scenario, unknown names, failing runs) end in a clear message and a
non-zero exit code, never a traceback.

SIGINT (Ctrl-C) and SIGTERM stop every command cleanly: a run stops at a step boundary, its
FMUs are terminated, freed and their temporary folders removed, the results up to then are
written, and the exit code is 130 (SIGINT) or 143 (SIGTERM).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import FrameType
from typing import Any

from . import tempdirs
from .errors import L1fmuError
from .interrupts import SIGNALS, Interrupted, deferred_signals, handle_signal
from .sweep.cli import add_parser as add_sweep_parser
from .timegrid import TIME_TOLERANCE


class Progress:
    """Progress of a long job on stderr, once it has taken ``delay`` seconds: a bar redrawn in
    place on a terminal, else one line every ``interval`` seconds (logs, pipes, CI)."""

    def __init__(self, label: str, delay: float = 2.0, stream=sys.stderr, interval: float = 5.0,
                 enabled: bool = True):
        self.label, self.delay, self.stream, self.interval = label, delay, stream, interval
        self.t0: float | None = None
        self.last_line = -float("inf")
        self.shown = False
        self.enabled = enabled
        self.terminal = stream.isatty()

    def __call__(self, fraction: float) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.t0 is None:
            self.t0 = now
        elapsed = now - self.t0
        if elapsed < self.delay and not self.shown:
            return
        eta = elapsed / fraction - elapsed if fraction > 0 else 0.0
        text = f"{100 * fraction:5.1f}%  {elapsed:6.1f} s elapsed, {eta:6.1f} s left"
        if self.terminal:
            width = 30
            filled = int(width * fraction)
            self.stream.write(f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] {text}")
            if fraction >= 1.0:
                self.stream.write("\n")
        elif now - self.last_line >= self.interval or (fraction >= 1.0 and self.shown):
            self.stream.write(f"{self.label}: {text.strip()}\n")
            self.last_line = now
        else:
            return
        self.shown = True
        self.stream.flush()

    def end_line(self) -> None:
        """End a bar cut short (before another message)."""
        if self.shown and self.terminal:
            self.stream.write("\n")


_NOTHING_RUN = "before the first communication point; no results written"


def _cmd_run(args: argparse.Namespace) -> int:
    from .paths import output_folder

    out = output_folder(args.out, "--out")
    progress = Progress(Path(args.scenario).stem, enabled=not args.quiet)
    try:
        from .metrics.evaluate import format_summary
        from .violations import EXIT_VIOLATED, summary_lines
        from .runner import run_to_folder

        report = run_to_folder(args.scenario, out, engine=args.engine, fmu_dir=Path(args.fmu_dir),
                               progress=progress)
    except Interrupted as exc:
        progress.end_line()
        if exc.saved is None:
            exc.note = _NOTHING_RUN
        raise
    try:
        violated = [f"violated: {line}" for line in summary_lines(report.violations, report.steps)]
        if report.failure is not None:
            last = report.result.time[-1] if len(report.result.time) else report.scenario.start
            if not report.violated:
                print(f"error: {report.failure}", file=sys.stderr)
            print("\n".join(violated), file=sys.stderr)
            print(f"results up to t = {last:.6g} s are in {out / 'results.csv'}", file=sys.stderr)
            return EXIT_VIOLATED if report.violated else 1
        print(format_summary(report.metrics))
        print(f"\n{report.scenario.title or Path(args.scenario).stem}: {report.steps} steps in "
              f"{report.wall_time:.2f} s wall ({report.real_time_factor:.1f}x real time), "
              f"engine {args.engine}")
        print(f"wrote {out / 'results.csv'}, {out / 'metrics.json'} and {out / 'run.json'}")
        if violated:
            print("\n".join(violated), file=sys.stderr)
            return EXIT_VIOLATED
        return 0
    except Interrupted as exc:  # while reporting: the files are complete
        if report.failure is None:
            exc.result, exc.t, exc.saved = report.result, report.scenario.stop, out / "results.csv"
        raise


def _cmd_export(args: argparse.Namespace) -> int:
    from .fmi.export import export
    from .paths import output_folder

    if args.scenario is not None:
        from .cosim.scenario_export import export_scenario

        if args.names:
            raise L1fmuError("give either component types or --scenario, not both")
        print(export_scenario(args.scenario, output_folder(args.out, "--out")))
        return 0
    for fmu in export(args.names or None, output_folder(args.out, "--out")):
        print(f"{fmu.path}  {fmu.guid}")
    return 0


def _cmd_check(args: argparse.Namespace) -> int:
    from .fmi.check import check_fmu

    failed = 0
    for path in args.fmus:
        found = check_fmu(path)
        print(f"{path}: {found.summary()}")
        for kind, messages in (("problem", found.problems), ("warning", found.warnings),
                               ("note", found.notes)):
            for message in messages:
                print(f"  {kind}: {message}")
        failed += bool(found.problems)
    return 1 if failed else 0


def _cmd_ssp(args: argparse.Namespace) -> int:
    import warnings

    from .cosim.scenario import load_scenario
    from .cosim.ssp import write_ssp
    from .paths import output_file

    output = output_file(args.output, "-o")
    scenario = load_scenario(args.scenario)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        path = write_ssp(scenario, output, Path(args.fmu_dir))
    for warning in caught:
        print(f"warning: {warning.message}", file=sys.stderr)
    print(f"wrote {path}")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from .analysis.report import EXPERIMENTS, build_report
    from .paths import PathError, output_folder

    folder = Path(args.scenarios)
    missing = [f"{n}.toml" for n in EXPERIMENTS if not (folder / f"{n}.toml").is_file()]
    if missing:
        raise PathError(f"--scenarios {args.scenarios} lacks {len(missing)} of the paper's "
                        f"scenario files ({', '.join(missing[:3])}"
                        f"{', ...' if len(missing) > 3 else ''}): start `l1fmu report` in the "
                        "repository root or pass --scenarios FOLDER")
    t0 = time.perf_counter()
    path = build_report(output_folder(args.out, "--out"), engine=args.engine,
                        fmu_dir=Path(args.fmu_dir),
                        progress=Progress("report", delay=0.0, enabled=not args.quiet),
                        scenario_dir=Path(args.scenarios))
    print(f"wrote {path} in {time.perf_counter() - t0:.0f} s")
    return 0


def _cmd_components(args: argparse.Namespace) -> int:
    from . import components

    for name in components.names():
        cls = components.get(name)
        print(f"{name:16s} {cls.summary}")
        if args.verbose:
            for var in cls.variables():
                shape = "x".join(map(str, var.shape)) or "scalar"
                unit = var.unit if isinstance(var.unit, str) else ",".join(var.unit)
                print(f"    {var.causality:9s} {var.name:18s} {shape:7s} [{unit}] "
                      f"{var.description}")
    return 0


FMU_DIR_HELP = "folder of the exported FMUs (default: fmus)"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``l1fmu`` command."""
    summary = " ".join((__doc__ or "").split("\n\n")[0].split())
    parser = argparse.ArgumentParser(prog="l1fmu", description=summary)
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="simulate a scenario file; write results.csv and metrics.json")
    run.add_argument("scenario", help="a scenario file (scenarios/*.toml) or an SSP 1.0 package "
                                      "(.ssp, as `l1fmu ssp` writes)")
    run.add_argument("--out", default="out", help="output folder (default: out)")
    run.add_argument("--engine", choices=("direct", "fmi"), default="fmi",
                     help="fmi (default): every component as an FMU through fmpy, exporting "
                          "missing or stale FMUs first; direct: l1fmu components in-process")
    run.add_argument("--fmu-dir", default="fmus", help=FMU_DIR_HELP)
    run.add_argument("-q", "--quiet", action="store_true", help="no progress line")
    run.set_defaults(func=_cmd_run)

    exp = sub.add_parser("export", help="build FMI 2.0 co-simulation FMUs of the components")
    exp.add_argument("names", nargs="*",
                     help="component types (default: all; see `l1fmu components`)")
    exp.add_argument("--out", default="fmus", help="destination folder (default: fmus)")
    exp.add_argument("--scenario", metavar="FILE",
                     help="build one FMU of this scenario file instead: its own master inside, "
                          "stepped by the host (docs/scenario-fmu.md)")
    exp.set_defaults(func=_cmd_export)

    chk = sub.add_parser("check", help="check FMU files (FMI 2.0 or 3.0) against their "
                         "standard: problems, warnings, notes")
    chk.add_argument("fmus", nargs="+", help="FMU files")
    chk.set_defaults(func=_cmd_check)

    ssp = sub.add_parser("ssp", help="write a scenario as an SSP 1.0 package (runs in libcosim)")
    ssp.add_argument("scenario", help="path to a scenarios/*.toml file")
    ssp.add_argument("-o", "--output", required=True, help="the .ssp file to write")
    ssp.add_argument("--fmu-dir", default="fmus", help=FMU_DIR_HELP)
    ssp.set_defaults(func=_cmd_ssp)

    rep = sub.add_parser("report", help="run the paper's experiments; write report.md, figures "
                                        "and report.json comparing them with the paper")
    rep.add_argument("--out", default="out/report", help="output folder (default: out/report)")
    rep.add_argument("--engine", choices=("fmi", "direct"), default="fmi",
                     help="fmi (default): through FMUs; direct: in-process components")
    rep.add_argument("--fmu-dir", default="fmus", help=FMU_DIR_HELP)
    rep.add_argument("--scenarios", default="scenarios",
                     help="folder of the paper's scenario files (default: scenarios)")
    rep.add_argument("-q", "--quiet", action="store_true", help="no progress line")
    rep.set_defaults(func=_cmd_report)

    add_sweep_parser(sub)

    comps = sub.add_parser("components", help="list the component types")
    comps.add_argument("-v", "--verbose", action="store_true", help="also list every variable")
    comps.set_defaults(func=_cmd_components)
    return parser


def interrupt_message(exc: Interrupted) -> str:
    """The one line the CLI prints for an interrupt."""
    text = str(exc)
    if exc.saved is not None and exc.result is not None and len(exc.result.time):
        last = float(exc.result.time[-1])
        at = last if exc.t is None else float(exc.t)
        same = abs(at - last) <= TIME_TOLERANCE * max(1.0, abs(at))
        upto = "then" if same else f"t = {last:.12g} s"
        text += f" at t = {at:.12g} s; results up to {upto} are in {exc.saved}"
    elif exc.note:
        text += f" {exc.note}"
    return text


def _note_signal(signum: int, frame=None) -> None:
    if SIGNALS.received is None:
        SIGNALS.received = signum


SignalHandler = Callable[[int, FrameType | None], Any] | int | signal.Handlers | None
"""What ``signal.getsignal`` returns and ``signal.signal`` takes."""


@contextlib.contextmanager
def _signal_handlers():
    """``handle_signal`` for SIGINT and SIGTERM (those not ignored), the previous handlers
    restored on exit. Yields the signals handled (none outside the main thread)."""
    handled: list[tuple[int, SignalHandler]] = []
    if threading.current_thread() is threading.main_thread():
        SIGNALS.reset()
        for signum in (signal.SIGINT, signal.SIGTERM):
            previous = signal.getsignal(signum)
            if previous is signal.SIG_IGN:  # e.g. SIGINT of a background job: stays ignored
                continue
            handled.append((signum, previous))
            signal.signal(signum, handle_signal)
    try:
        yield [signum for signum, _ in handled]
    finally:
        for number, handler in reversed(handled):
            signal.signal(number, handler if handler is not None else signal.SIG_DFL)


def _load_extension_modules() -> None:
    """Import the compiled modules every command uses (numpy, numba, scipy, fmpy, lxml).

    An exception raised while an extension module initialises (as ``handle_signal`` raises
    one) is turned into ``ImportError`` by the module's own C code, so these are loaded in a
    ``deferred_signals`` region: a signal is noted and raised after them, as ``Interrupted``.
    """
    import fmpy  # noqa: F401
    import lxml.etree  # noqa: F401
    import numba  # noqa: F401
    import numpy  # noqa: F401
    import scipy.linalg  # noqa: F401


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so that flushing it at exit raises no second BrokenPipeError."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``l1fmu`` console script; returns the exit code.

    SIGINT and SIGTERM are handled while the command runs (``handle_signal``: exit code 130 or
    143); once it has ended a signal is only noted, and the previous handlers are restored on
    return. (The interpreter's own shutdown after that, some 0.2 s, resets every handler to
    the default action: a signal then ends the process as the signal's default would.)
    """
    args = build_parser().parse_args(argv)
    tempdirs.remove_leftovers()  # of earlier l1fmu processes that were killed
    interrupted: Interrupted | None = None
    with _signal_handlers() as handled:
        try:
            try:
                try:
                    with deferred_signals():
                        _load_extension_modules()
                except Interrupted as exc:  # before the command started: say so as it would
                    exc.note = _NOTHING_RUN if args.func is _cmd_run else None
                    raise
                code = int(args.func(args) or 0)
            finally:  # from here on a signal is only noted: the outcome is reported in full
                for signum in handled:
                    signal.signal(signum, _note_signal)
        except Interrupted as exc:
            interrupted = exc
        except KeyboardInterrupt:
            interrupted = Interrupted(signal.SIGINT)
        except L1fmuError as exc:
            print(f"error: {exc}", file=sys.stderr)
            code = 2
        except BrokenPipeError:  # the reader of our output has gone (`l1fmu components | head`)
            _silence_stdout()
            code = 128 + signal.SIGPIPE  # what the shell reports for a program SIGPIPE ended
        if interrupted is None and SIGNALS.received is not None:
            # noted, but the command ended otherwise (e.g. the signal cut a compiler short)
            interrupted = Interrupted(SIGNALS.received)
        if interrupted is not None:
            print(interrupt_message(interrupted), file=sys.stderr)
            code = interrupted.exit_code
        return code


if __name__ == "__main__":
    sys.exit(main())
