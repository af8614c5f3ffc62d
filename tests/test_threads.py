"""jcmm_viz.threads: the process-wide settings numba reads when it starts."""

from __future__ import annotations


def test_numba_gets_a_cache_folder_it_can_write(monkeypatch, tmp_path):
    """Where numba could write neither the package's __pycache__ nor ~/.cache it would
    refuse to define the cached kernels: a folder of the user's own under the temporary
    directory is given instead; a writable place, or the user's NUMBA_CACHE_DIR, wins."""
    import os
    import tempfile

    from jcmm_viz import threads

    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(os, "access", lambda path, mode: True)
    threads.numba_cache_fallback()
    assert "NUMBA_CACHE_DIR" not in os.environ
    monkeypatch.setattr(os, "access", lambda path, mode: False)
    threads.numba_cache_fallback()
    assert os.environ["NUMBA_CACHE_DIR"] == os.path.join(
        tempfile.gettempdir(), f"jcmm-viz-numba-{os.getuid()}"
    )
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    threads.numba_cache_fallback()
    assert os.environ["NUMBA_CACHE_DIR"] == str(tmp_path)


def test_a_thread_count_numba_cannot_use_is_one_line_before_any_work(monkeypatch):
    """NUMBA_NUM_THREADS=0 stopped numba's import with a ValueError, which the commands
    called an internal error; a word was ignored with a warning nobody saw. Both are now
    refused by name (exit 2); empty means unset, as numba reads it."""
    from click.testing import CliRunner

    from jcmm_viz.cli.main import cli
    from jcmm_viz.threads import thread_setting_problem

    for value in ("0", "-2", "abc", "1.5", "٣"):
        monkeypatch.setenv("NUMBA_NUM_THREADS", value)
        assert f"NUMBA_NUM_THREADS={value!r} is not a number of threads" in thread_setting_problem()
    for value in ("1", " 2 ", "64", ""):
        monkeypatch.setenv("NUMBA_NUM_THREADS", value)
        assert thread_setting_problem() is None
    monkeypatch.delenv("NUMBA_NUM_THREADS")
    assert thread_setting_problem() is None

    monkeypatch.setenv("NUMBA_NUM_THREADS", "0")
    result = CliRunner().invoke(cli, ["track", "no-such.avi"])
    assert result.exit_code == 2
    assert result.output.strip().splitlines() == [
        "Error: the environment's NUMBA_NUM_THREADS='0' is not a number of threads (a whole "
        "number, 1 or more); unset it or set it to one"
    ]
    version = CliRunner().invoke(cli, ["--version"])  # needs no threads
    assert version.exit_code == 0 and version.output.startswith("jcmm-viz, version ")
