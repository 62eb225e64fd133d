"""A command's outputs are one transaction: synced before they are renamed, put in place together,
claimed by one writer, never an input however it is spelled, and signals end a command cleanly.

The file-system checks and the in-process command checks are quick (default suite); the tests that
kill a real ``posehmm`` process are marked slow.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from posehmm import _files
from posehmm.errors import InvalidValueError
from cli_helpers import CLI, one_error_line, run


def leftovers(folder: Path) -> list[str]:
    """Hidden temporary names, moved-aside folders and claim files left in ``folder``."""
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


# ------------------------------------------------------------------------------ synced before renamed

def _watch_syncs(monkeypatch):
    """Record the inode of every file ``fsync``-ed and check, at each rename, that what is renamed
    into place was synced (with its final size) first."""
    synced: dict[int, int] = {}
    renamed: list[str] = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        real_fsync(fd)
        st = os.fstat(fd)
        synced[st.st_ino] = st.st_size

    def replace(src, dst, *a, **k):
        st = os.stat(src)
        if str(src) not in _files._PARTIAL:      # a target moved aside, not new content
            pass
        elif not os.path.isdir(src):
            assert synced.get(st.st_ino) == st.st_size, f"{src} renamed to {dst} before its data was synced"
        else:
            for root, _, names in os.walk(src):
                for n in names:
                    s = os.stat(os.path.join(root, n))
                    assert synced.get(s.st_ino) == s.st_size, f"{n} in {src} renamed before it was synced"
        renamed.append(str(dst))
        return real_replace(src, dst, *a, **k)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    monkeypatch.setattr(_files, "_exchange", lambda a, b: False)     # every folder replacement through os.replace
    return renamed


def test_every_writer_syncs_its_data_before_the_rename(tmp_path, monkeypatch):
    """A rename before the flush and fsync would let a full disk or a crash destroy the old file."""
    renamed = _watch_syncs(monkeypatch)
    (tmp_path / "old.json").write_text("old")
    _files.atomic_write_text(tmp_path / "old.json", "x" * 100_000)
    _files.atomic_savez(tmp_path / "a.npz", {"x": np.arange(10_000.0)})
    with _files.atomic_path(tmp_path / "fig.png") as tmp:
        tmp.write_bytes(b"\x89PNG" * 5000)
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "old").write_text("old")
    with _files.atomic_dir(tmp_path / "d") as d:
        (d / "a.txt").write_text("a" * 5000)
        (d / "sub").mkdir()
        (d / "sub" / "b.txt").write_text("b" * 5000)
    assert len(renamed) >= 5
    assert (tmp_path / "old.json").read_text() == "x" * 100_000
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == ["a.txt", "sub"]
    assert leftovers(tmp_path) == []


def test_a_transaction_syncs_before_it_commits(tmp_path, monkeypatch):
    _watch_syncs(monkeypatch)
    with _files.transaction() as t:
        t.claim(tmp_path / "r.json")
        t.claim(tmp_path / "out")
        _files.atomic_write_text(tmp_path / "r.json", "{}")
        with _files.atomic_dir(tmp_path / "out") as d:
            (d / "x.txt").write_text("x" * 4096)
    assert (tmp_path / "r.json").read_text() == "{}" and (tmp_path / "out" / "x.txt").exists()


# ------------------------------------------------------------------------------ all outputs or none

def test_outputs_appear_together_or_not_at_all(tmp_path):
    def write_all():
        _files.atomic_write_text(tmp_path / "r.json", "{}")
        with _files.atomic_path(tmp_path / "r.png") as tmp:
            tmp.write_bytes(b"png")
        with _files.atomic_dir(tmp_path / "out") as d:
            (d / "a.txt").write_text("a")

    with pytest.raises(RuntimeError):
        with _files.transaction() as t:
            for name in ("r.json", "r.png", "out"):
                t.claim(tmp_path / name)
            write_all()
            assert not (tmp_path / "r.json").exists() and not (tmp_path / "out").exists()   # deferred
            assert _files.staged(tmp_path / "r.json").read_text() == "{}"
            raise RuntimeError("a later step failed")
    assert list(tmp_path.iterdir()) == []
    with _files.transaction() as t:
        for name in ("r.json", "r.png", "out"):
            t.claim(tmp_path / name)
        write_all()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "r.json", "r.png"]


def test_an_interrupt_removes_deferred_outputs_and_claims(tmp_path):
    """What the command line's signal handler runs before it exits."""
    with pytest.raises(KeyboardInterrupt):
        with _files.transaction() as t:
            t.claim(tmp_path / "m.npz")
            _files.atomic_savez(tmp_path / "m.npz", {"x": np.zeros(3)})
            assert leftovers(tmp_path)          # the deferred file and the claim
            _files.remove_partial_outputs()
            assert list(tmp_path.iterdir()) == []
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == [] and not _files._PARTIAL


def test_a_failing_command_leaves_none_of_its_outputs(tmp_path, capsys, monkeypatch):
    """The model is written, then a later step fails: neither the model nor the JSON stays."""
    import posehmm.cli.fit as fit

    def fail(*a, **k):
        raise InvalidValueError("the report failed")

    monkeypatch.setattr(fit, "report", fail)
    rc, out, err = run(capsys, "fit", "demo", "--method", "hmm", "--states", "2", "--out", tmp_path / "m.npz",
                       "--json", tmp_path / "r.json", "--quiet")
    assert rc == 2 and "the report failed" in one_error_line(err)
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------------- folders replaced

@pytest.mark.parametrize("exchange", [True, False])
def test_a_folder_being_replaced_is_never_missing(tmp_path, monkeypatch, exchange, request):
    """A signal between the renames of a folder replacement is held back until the new folder is in
    place: the path always holds the old folder or the new one, and nothing is left aside."""
    # Python's own SIGINT handler, also where the suite was started as a background job (which
    # starts with SIGINT ignored, and then no KeyboardInterrupt could arrive).
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    request.addfinalizer(lambda: signal.signal(signal.SIGINT, previous))
    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("old")
    real_replace, real_exchange = os.replace, _files._exchange
    seen = []

    def interrupted(call):
        def wrapper(*a, **k):
            os.kill(os.getpid(), signal.SIGINT)     # arrives in the middle of the replacement
            seen.append(os.path.isdir(out))
            result = call(*a, **k)
            seen.append(os.path.isdir(out))
            return result
        return wrapper

    monkeypatch.setattr(os, "replace", interrupted(real_replace))
    monkeypatch.setattr(_files, "_exchange", interrupted(real_exchange) if exchange else (lambda a, b: False))
    with pytest.raises(KeyboardInterrupt):
        with _files.atomic_dir(out) as d:
            (d / "new.txt").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == ["new.txt"] and seen
    if exchange:                                  # one step: the path is never even briefly missing
        assert all(seen)
    assert leftovers(tmp_path) == [] and not _files._PARTIAL


def test_an_output_link_stays_a_link(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    (real / "old.txt").write_text("old")
    (tmp_path / "slink").symlink_to(real)
    (tmp_path / "target.json").write_text("old")
    (tmp_path / "flink.json").symlink_to(tmp_path / "target.json")
    with _files.transaction() as t:
        t.claim(tmp_path / "slink")
        t.claim(tmp_path / "flink.json")
        with _files.atomic_dir(tmp_path / "slink") as d:
            (d / "new.txt").write_text("new")
        _files.atomic_write_text(tmp_path / "flink.json", "new")
    assert (tmp_path / "slink").is_symlink() and (tmp_path / "flink.json").is_symlink()
    assert sorted(p.name for p in real.iterdir()) == ["new.txt"]
    assert (tmp_path / "target.json").read_text() == "new"
    assert leftovers(tmp_path) == []


# ---------------------------------------------------------------------------- inputs, however spelled

def _spellings(tmp_path: Path, f: Path) -> list[Path]:
    """Other names of the file ``f``: absolute, through ``..``, a symbolic link, a hard link."""
    (tmp_path / "sub").mkdir(exist_ok=True)
    sym = tmp_path / f"sym{f.suffix}"
    sym.symlink_to(f)
    hard = tmp_path / f"hard{f.suffix}"
    os.link(f, hard)
    return [f.resolve(), tmp_path / "sub" / ".." / f.name, sym, hard]


def test_an_input_is_refused_as_output_however_it_is_spelled(tmp_path, monkeypatch):
    from posehmm.cli._options import check_output

    f = tmp_path / "x.json"
    f.write_text("precious")
    monkeypatch.chdir(tmp_path)
    for out in _spellings(tmp_path, f):
        for given in (Path("x.json"), f):
            with pytest.raises(InvalidValueError, match="is one of the inputs"):
                check_output("--json", out, suffixes=(".json",), inputs=[given], force=True)
    assert f.read_text() == "precious"


def test_an_input_inside_an_output_folder_is_refused_however_it_is_spelled(tmp_path):
    from posehmm.cli._options import check_output

    outside = tmp_path / "m.npz"
    outside.write_bytes(b"model")
    links = tmp_path / "links"
    links.mkdir()
    (links / "m.npz").symlink_to(outside)          # the measured loss: this link was deleted
    os.link(outside, links / "hard.npz")
    for given in (links / "m.npz", tmp_path / "sub" / ".." / "links" / "m.npz", links / "hard.npz"):
        (tmp_path / "sub").mkdir(exist_ok=True)
        for out in (links, links.resolve(), tmp_path / "sub" / ".." / "links"):
            with pytest.raises(InvalidValueError, match="holds the input"):
                check_output("--out", out, suffixes=None, inputs=[given], force=True, folder=True)
    slink = tmp_path / "slink"
    slink.symlink_to(links)
    with pytest.raises(InvalidValueError, match="holds the input"):
        check_output("--out", slink, suffixes=None, inputs=[links / "m.npz"], force=True, folder=True)
    assert (links / "m.npz").is_symlink() and outside.read_bytes() == b"model"


def test_the_cli_keeps_an_input_link_inside_the_output_folder(tmp_path, capsys):
    links = tmp_path / "links"
    links.mkdir()
    (tmp_path / "m.npz").write_bytes(b"not read")
    (links / "m.npz").symlink_to(tmp_path / "m.npz")
    rc, _, err = run(capsys, "sample", "--model", links / "m.npz", "--out", links, "--force")
    assert rc == 2 and "holds the input" in one_error_line(err)
    assert (links / "m.npz").is_symlink()


def test_a_dangling_link_is_an_existing_output(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("d.json").symlink_to("nowhere.json")
    rc, _, err = run(capsys, "score", "--model", "m.npz", "demo", "--json", "d.json")
    assert rc == 2 and "d.json exists (a dangling symbolic link)" in one_error_line(err)
    assert os.path.islink("d.json") and not os.path.exists("nowhere.json")


# ------------------------------------------------------------------------------------- one writer

_HOLDER = textwrap.dedent("""
    import sys, time
    from posehmm import _files
    t = _files.Transaction()
    t.claim(sys.argv[1])
    print("claimed", flush=True)
    time.sleep(60)
""")


def test_a_second_writer_is_refused_at_once_and_a_dead_ones_claim_is_taken_over(tmp_path, capsys):
    out = tmp_path / "same.npz"
    holder = subprocess.Popen([sys.executable, "-c", _HOLDER, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "claimed"
        t0 = time.perf_counter()
        rc, _, err = run(capsys, "fit", "demo", "--method", "hmm", "--out", out)
        assert time.perf_counter() - t0 < 5
        line = one_error_line(err)
        assert rc == 2 and f"being written by another posehmm process (pid {holder.pid})" in line, line
    finally:
        holder.kill()
        holder.wait()
        holder.stdout.close()
    claim_file = tmp_path / f".same.npz{_files.CLAIM_SUFFIX}"
    assert claim_file.exists()                    # SIGKILL leaves the file; its lock died with the process
    with _files.transaction() as t:
        t.claim(out)
        assert claim_file.read_text().strip() == str(os.getpid())
        _files.atomic_savez(out, {"x": np.zeros(1)})
    assert out.exists() and not claim_file.exists()


# -------------------------------------------------------------------------------- flags before JAX

@pytest.mark.parametrize("argv, message", [
    (["fit", "demo", "--out", "z.txt"], "--out z.txt: expected a .npz file name"),
    (["reproduce", "--data-dir", ".", "--out", "r", "--methods", "bogus"], "unknown model kind 'bogus'"),
    (["score", "--model", "m.npz", "demo", "--mc", "5", "--seed", "18446744073709551616"], "--seed must be between"),
    (["score", "--model", "m.npz", "demo", "--mc", "100000"], "--mc must be between 0 and 1000"),
    (["view", "demo", "--out", "v.html", "--seed", "-1"], "--seed must be between 0 and"),
    (["evaluate", "synthesis", "--model", "m.npz", "--seed", str(2**64)], "--seed must be between"),
    (["reproduce", "--data-dir", ".", "--out", "r", "--seeds", str(2**63)], "--seeds must be between"),
])
def test_bad_requests_are_refused_before_jax_loads(argv, message, tmp_path):
    code = ("import sys; from posehmm.cli.main import main; rc = main(sys.argv[1:]); "
            "print('jax' in sys.modules); sys.exit(rc)")
    r = subprocess.run([sys.executable, "-c", code, *argv], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stdout.strip() == "False", (r.stdout, r.stderr)
    assert message in one_error_line(r.stderr)


def test_reproduce_takes_quiet():
    from posehmm.cli.main import build_parser

    args = build_parser().parse_args(["reproduce", "--data-dir", "d", "--out", "r", "--quiet"])
    assert args.quiet is True


# ------------------------------------------------------------------------------ signals (real runs)

@pytest.fixture(scope="module")
def small_model(tmp_path_factory):
    folder = tmp_path_factory.mktemp("small")
    r = subprocess.run(CLI + ["fit", "demo", "--method", "hmm", "--states", "3", "--out", "m.npz", "--quiet"],
                       cwd=folder, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return folder / "m.npz"


def _run_then(code_before: str, argv, cwd, timeout=300):
    """Run ``posehmm ARGV`` as the console script does, after ``code_before`` (which patches a step
    to send a signal at a chosen moment)."""
    code = textwrap.dedent(code_before) + "\nimport sys\nfrom posehmm.cli.main import entry\nsys.argv[1:] = " \
        + repr([str(a) for a in argv]) + "\nentry()\n"
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
@pytest.mark.parametrize("sig, code", [("SIGTERM", 143), ("SIGHUP", 129)])
def test_sigterm_and_sighup_during_sample_leave_nothing(sig, code, small_model, tmp_path):
    """The measured leftover: SIGTERM left ``.s.XXXX.tmp/`` behind and exited without a line."""
    argv = ["sample", "--model", str(small_model), "--num", "4", "--frames", "3000", "--gif", "--out", "s"]
    p = subprocess.Popen(CLI + argv, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(6.0)
    p.send_signal(getattr(signal, sig))
    _, err = p.communicate(timeout=120)
    assert p.returncode == code and err.strip().splitlines()[-1] == "error: terminated", (p.returncode, err)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_a_signal_after_the_plot_leaves_none_of_the_outputs(small_model, tmp_path):
    """evaluate reconstruction with --json, --plot and --animate, terminated once the plot is written:
    neither the plot nor anything else stays (they are one transaction)."""
    patch = """
        import os, signal, time
        import posehmm.viz.reconstruction as rec
        def animate(*a, **k):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(30)
        rec.animate_reconstruction = animate
    """
    r = _run_then(patch, ["evaluate", "reconstruction", "--model", small_model, "demo", "--hide", "left_leg",
                          "--json", "r.json", "--plot", "r.png", "--animate", "r.gif", "--quiet"], tmp_path)
    assert r.returncode == 143 and r.stderr.strip().splitlines()[-1] == "error: terminated", r.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_a_signal_after_success_does_not_turn_it_into_a_failure(small_model, tmp_path):
    patch = """
        import os, signal, time
        import posehmm.cli.main as cli
        real_exit = cli._exit
        def late_exit(code):
            cli._exit = real_exit                    # the handler's own exit
            os.kill(os.getpid(), signal.SIGTERM)     # e.g. timeout firing while the interpreter shuts down
            time.sleep(0.5)
            real_exit(99)                            # not reached: the handler exits first
        cli._exit = late_exit
    """
    r = _run_then(patch, ["score", "--model", small_model, "demo", "--json", "s.json", "--quiet"], tmp_path)
    assert r.returncode == 0, (r.returncode, r.stderr)
    assert json.loads((tmp_path / "s.json").read_text())["kind"] == "hmm" and leftovers(tmp_path) == []


@pytest.mark.slow
def test_an_interrupted_adversarial_fit_leaves_neither_model_nor_log(tmp_path):
    """The measured mix: interrupted after its last checkpoint, the fit left the model without --log-dir."""
    patch = """
        import os, signal, time
        import posehmm.viz.training as training
        def plot(*a, **k):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(30)
        training.plot_adversarial_log = plot
    """
    argv = ["fit", "demo", "--method", "hhmm-a", "--states", "3", "--epochs", "2", "--log-dir", "alog",
            "--out", "a.npz", "--quiet"]
    r = _run_then(patch, argv, tmp_path)
    assert r.returncode == 130 and r.stderr.strip().splitlines()[-1] == "error: interrupted", r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz.checkpoint"]      # the documented exception
    r = subprocess.run(CLI + argv[:-1] + ["--resume", "--epochs", "1", "--quiet"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    line = one_error_line(r.stderr)
    assert r.returncode == 2 and "2 epochs done" in line and "1 asked for" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz.checkpoint"]


# ---------------------------------------------------------------------------- overlapping outputs

def test_one_command_cannot_name_one_output_twice_or_nest_them(tmp_path, capsys):
    """The measured loss: ``--out a.npz --log-dir a.npz`` left a folder of logs where the model was."""
    with _files.transaction() as t:
        t.claim(tmp_path / "a.npz", "--out")
        with pytest.raises(_files.OutputClaimedError, match="names the same output as --out"):
            t.claim(tmp_path / "a.npz", "--log-dir")
        t.claim(tmp_path / "alog", "--log-dir")
        with pytest.raises(_files.OutputClaimedError, match="lie one inside the other"):
            t.claim(tmp_path / "alog" / "r.json", "--json")
    rc, _, err = run(capsys, "fit", "demo", "--method", "hhmm-a", "--states", "2", "--epochs", "1",
                     "--out", tmp_path / "m.npz", "--log-dir", tmp_path / "m.npz")
    assert rc == 2 and "names the same output as --out" in one_error_line(err)
    assert list(tmp_path.iterdir()) == []


def test_a_commit_that_cannot_complete_puts_nothing_in_place(tmp_path):
    with pytest.raises(OSError, match="now a folder"):
        with _files.transaction() as t:
            t.claim(tmp_path / "r.json")
            t.claim(tmp_path / "r.gif")
            _files.atomic_write_text(tmp_path / "r.json", "{}")
            _files.atomic_write_text(tmp_path / "r.gif", "gif")
            (tmp_path / "r.gif").mkdir()          # someone made a folder there meanwhile
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.gif"] and not any((tmp_path / "r.gif").iterdir())


def test_outputs_inside_a_folder_another_process_writes_are_refused(tmp_path, capsys):
    folder = tmp_path / "s"
    folder.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", _HOLDER, str(folder)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "claimed"
        rc, _, err = run(capsys, "score", "--model", tmp_path / "m.npz", "demo", "--json", folder / "x.json")
        assert rc == 2 and f"which another posehmm process (pid {holder.pid}) is writing" in one_error_line(err)
    finally:
        holder.kill()
        holder.wait()
        holder.stdout.close()
    (folder / "old.txt").write_text("old")
    inner = folder / "x.json"
    holder = subprocess.Popen([sys.executable, "-c", _HOLDER, str(inner)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "claimed"
        with pytest.raises(_files.OutputClaimedError, match=f"holds an output another posehmm process \\(pid {holder.pid}\\)"):
            with _files.transaction() as t:
                t.claim(folder, "--out")
    finally:
        holder.kill()
        holder.wait()
        holder.stdout.close()


def test_a_file_output_ending_in_a_slash_is_refused(tmp_path):
    from posehmm.cli._options import check_output

    with pytest.raises(InvalidValueError, match="names a folder"):
        check_output("--json", f"{tmp_path}/r.json/", suffixes=(".json",))
