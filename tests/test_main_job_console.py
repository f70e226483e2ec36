"""The main job's console: progress bars redraw on a terminal and log a line now and then when piped, and the
training curve is drawn at the exact steps LeRobot logged, not at its rounded labels."""

from __future__ import annotations

import importlib.util
import io
from pathlib import Path

from lerobot.utils.utils import format_big_number

ROOT = Path(__file__).resolve().parent.parent


def _main_job():
    spec = importlib.util.spec_from_file_location("main_job", ROOT / "scripts" / "main_job.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _tqdm_like(n: int) -> bytes:
    """What a tqdm bar writes to a pipe: a redraw per update behind "\\r", a newline when it closes."""
    out = "starting\n" + "".join(f"\rTraining: {i}/{n}" for i in range(n + 1)) + "\n" + "done\r\n"
    return out.encode()


def test_pieces_split_redraws_from_lines_and_keep_windows_newlines_whole():
    job = _main_job()
    pieces = list(job._pieces(io.BytesIO(_tqdm_like(3))))
    assert pieces[0] == ("starting", "\n")
    assert [p for p, end in pieces if end == "\r"] == ["", "Training: 0/3", "Training: 1/3", "Training: 2/3"]
    assert pieces[-2:] == [("Training: 3/3", "\n"), ("done", "\n")]


def test_a_pipe_gets_a_progress_line_now_and_then_and_every_bars_final_state():
    job = _main_job()
    out = io.StringIO()
    stream = job._Stream(out, tty=False, every=3600.0)
    for piece, end in job._pieces(io.BytesIO(_tqdm_like(2000))):
        stream.write(piece, end)
    lines = out.getvalue().splitlines()
    # 2001 redraws became one line (the first) plus the bar's final state, not 2001 lines
    assert lines == ["starting", "Training: 0/2000", "Training: 2000/2000", "done"]


def test_a_terminal_gets_every_redraw_in_place():
    job = _main_job()
    out = io.StringIO()
    stream = job._Stream(out, tty=True)
    for piece, end in job._pieces(io.BytesIO(_tqdm_like(5))):
        stream.write(piece, end)
    assert out.getvalue().count("\r") == 6 and out.getvalue().endswith("Training: 5/5\ndone\n")


def test_training_curve_uses_exact_steps_not_lerobots_rounded_labels():
    job = _main_job()
    log_freq = 100
    log = "".join(
        f"INFO ot_train.py:635 step:{format_big_number(s)} smpl:{format_big_number(64 * s)} loss:{1.0 / s:.6f} grdn:1\n"
        for s in range(log_freq, 5001, log_freq)
    )
    steps, losses = job.training_curve(log, log_freq)
    assert steps == list(range(100, 5001, 100))  # the labels alone give 1000 for every step from 1000 to 1400
    assert len(set(steps)) == len(steps) and losses[0] == 0.01


def test_training_curve_falls_back_to_the_labels_when_the_count_disagrees():
    job = _main_job()
    # a resumed run: its first logged line is step 3000, not step 100
    log = "".join(f"step:{format_big_number(s)} smpl:1K loss:0.5 grdn:1\n" for s in (3000, 3100, 3200))
    steps, _ = job.training_curve(log, 100)
    assert steps == [3000, 3000, 3000]


def test_upstream_notices_stay_off_the_console():
    job = _main_job()
    quiet = job._UpstreamNoise()
    lines = [
        "AdroitHandRelocateDense-v1, AdroitHandHammerDense-v1, AdroitHandDoorDense-v1 environment's reward functions were updated",
        "WARNING Could not load libtorchcodec. Likely causes:",
        "   1. FFmpeg is not properly installed",
        "'torchcodec' is installed but cannot be loaded (see the error above). Falling back to 'pyav' as a default decoder.",
        "INFO step:100 loss:0.5",
    ]
    assert [line for line in lines if quiet.show(line)] == ["INFO step:100 loss:0.5"]
