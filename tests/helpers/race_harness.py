"""The race harness of ``tests/io/test_files.py``: processes forked once, which
meet at a barrier before every trial and then all try at once to take a
folder's lock, or to write one new file.

It imports granpde only inside the racers, so that it can measure an older
tree too (``PYTHONPATH=<old tree>:tests python -c
"from helpers.race_harness import ..."``).
"""

from __future__ import annotations

import multiprocessing as mp
import subprocess
import time
from pathlib import Path


def dead_pid() -> int:
    """The id of a process that has ended."""
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


#: racers per trial (the machine has 2 cores: more wait for a core, which
#: widens the windows between a check and an act rather than closing them)
RACERS = 3
#: seconds a holder keeps the lock: long enough that a second holder, if it
#: gets in, is seen while the first still holds
HOLD = 0.002


def _lock_racer(folder, barrier, holders, most, wins, trials) -> None:
    from granpde.io.lock import FolderLock

    for _ in range(trials):
        barrier.wait()  # the trial's start (the folder is prepared)
        try:
            with FolderLock(folder, "race"):
                with holders.get_lock():
                    holders.value += 1
                    most.value = max(most.value, holders.value)
                time.sleep(HOLD)
                with holders.get_lock():
                    holders.value -= 1
                with wins.get_lock():
                    wins.value += 1
        except Exception:  # noqa: BLE001, S110 - refused: busy (or the old code's lock errors)
            pass
        barrier.wait()  # the trial's end


def _file_racer(folder, barrier, wins, trials, index) -> None:
    from granpde.io.atomic import write_atomic

    for trial in range(trials):
        barrier.wait()
        try:
            write_atomic(Path(folder) / f"t{trial}.nc", f"{index}".encode())
        except FileExistsError:
            pass
        else:
            wins[trial * RACERS + index] = 1
        barrier.wait()


def race_lock(folder: Path, trials: int) -> tuple[int, int]:
    """``trials`` races for the lock of ``folder``: (trials with two holders,
    trials in which nobody got it)."""
    ctx = mp.get_context("fork")
    barrier = ctx.Barrier(RACERS + 1)
    holders, most, wins = ctx.Value("i", 0), ctx.Value("i", 0), ctx.Value("i", 0)
    args = (str(folder), barrier, holders, most, wins, trials)
    procs = [ctx.Process(target=_lock_racer, args=args) for _ in range(RACERS)]
    for proc in procs:
        proc.start()
    double = nobody = 0
    dead = dead_pid()
    try:
        for trial in range(trials):
            lock = folder / ".lock"
            if trial % 2:
                lock.write_text(f"{dead}\n")  # a killed run's lock
            else:
                lock.unlink(missing_ok=True)
            most.value = wins.value = 0
            barrier.wait(timeout=30)
            barrier.wait(timeout=30)
            double += most.value > 1
            nobody += wins.value == 0
    finally:
        for proc in procs:
            proc.join(timeout=30)
            if proc.is_alive():
                proc.kill()
    return double, nobody


def race_files(folder: Path, trials: int) -> tuple[int, int]:
    """``trials`` races of ``RACERS`` writers for a new file: (trials where
    more than one was told it wrote, trials whose file is not the winner's)."""
    ctx = mp.get_context("fork")
    barrier = ctx.Barrier(RACERS + 1)
    wins = ctx.Array("b", trials * RACERS)
    procs = [
        ctx.Process(target=_file_racer, args=(str(folder), barrier, wins, trials, i))
        for i in range(RACERS)
    ]
    for proc in procs:
        proc.start()
    dead = dead_pid()
    try:
        for trial in range(trials):
            if trial % 2:  # a writer killed while it wrote this name
                (folder / f".t{trial}.nc.{dead}.abcdef.tmp").write_bytes(b"half")
            barrier.wait(timeout=30)
            barrier.wait(timeout=30)
    finally:
        for proc in procs:
            proc.join(timeout=30)
            if proc.is_alive():
                proc.kill()
    several = wrong = 0
    for trial in range(trials):
        won = [i for i in range(RACERS) if wins[trial * RACERS + i]]
        several += len(won) > 1
        text = (folder / f"t{trial}.nc").read_text()
        wrong += len(won) != 1 or text != str(won[0])
    return several, wrong
