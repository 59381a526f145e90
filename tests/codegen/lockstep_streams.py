"""Lockstep input streams for the generated controllers' tests: taken from a replay of a recording
(what `plcnet replay --external` sends a program), and changed at random (frames lost, repeated,
damaged, a node's frames missing for a while, resets, late scans, crashes, drops) so that paths a
fault-free run never takes are compared between the C program and the Python reference."""

from __future__ import annotations

import random
import shlex
import subprocess
from pathlib import Path

from plcnet.cli import main as plcnet_main


def capture(recording: Path, node: str, program: Path, into: Path) -> list[str]:
    """The lines `plcnet replay --verify --external NODE=...` gives controller `node` (the program
    answers them; it must pass the replay for the whole stream to be sent)."""
    command = f"sh -c {shlex.quote(f'tee {shlex.quote(str(into))} | {shlex.quote(str(program))} --lockstep')}"
    code = plcnet_main(["replay", str(recording), "--verify", "--external", f"{node}={command}"])
    assert code == 0, f"{program} does not pass the replay of {recording}"
    return into.read_text().splitlines()


def _time(line: str) -> float:
    return float(line[1:line.index(")")]) if line.startswith("(") else float(line.split(" ")[1])


def mutate(lines: list[str], seed: int, rate: float = 0.03) -> list[str]:
    """`lines` with random faults; the first (start) and the last (quit) kept."""
    rng = random.Random(seed)
    out: list[str] = [lines[0]]
    silent_id: str | None = None
    silent_until = -1.0
    frame_ids = sorted({line.split(" ")[2][:3] for line in lines if line.startswith("(")})
    crashed = False
    for line in lines[1:-1]:
        t = _time(line)
        if silent_id is None and frame_ids and rng.random() < rate / 10:
            silent_id, silent_until = rng.choice(frame_ids), t + rng.choice((0.2, 0.5, 1.0, 4.0))
        if silent_id is not None and t > silent_until:
            silent_id = None
        if line.startswith("("):
            ident, data = line.split(" ")[2].split("#")
            if ident == silent_id or rng.random() < rate:
                continue
            if data and rng.random() < rate:
                i = rng.randrange(len(data) // 2)
                byte = int(data[2 * i:2 * i + 2], 16) ^ (1 << rng.randrange(8))
                data = f"{data[:2 * i]}{byte:02X}{data[2 * i + 2:]}"
                line = f"{line.split(' ')[0]} can0 {ident}#{data}"
            out.append(line)
            if rng.random() < rate:
                out.append(line)
        elif line.startswith("scan "):
            words = line.split(" ")
            if rng.random() < rate / 2 and "reset" not in words:
                words.insert(2, "reset")
            if rng.random() < rate / 5:
                words.append(f"late={rng.choice((0.003, 0.02, 0.7)):.9f}")
            if rng.random() < rate / 5:
                words.append(f"skipped={rng.randrange(1, 4)}")
            out.append(" ".join(words))
            if rng.random() < rate / 10:
                out.append(f"{'resume' if crashed else 'crash'} {words[1]}")
                crashed = not crashed
            elif rng.random() < rate / 10:
                out.append(f"drop {words[1]}")  # what was delivered dropped unread (a start's)
        elif line.startswith("heartbeat ") and rng.random() < rate:
            continue
        else:
            out.append(line)
    out.append(lines[-1])
    return out


def answers(argv: list[str], lines: list[str]) -> list[str]:
    """What a lockstep program writes for `lines` (its handshake first)."""
    done = subprocess.run(argv, input="".join(line + "\n" for line in lines), capture_output=True,
                          text=True, timeout=600, check=False)
    return done.stdout.splitlines()
