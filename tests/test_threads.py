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
