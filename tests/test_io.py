"""core/io: atomic writes leave whole files with an ordinary file mode."""

import os
import stat

from passivelink.core.io import FILE_MODE, atomic_write, write_text


def test_atomic_files_get_the_mode_open_would_give_them(tmp_path):
    # mkstemp creates 0600 files; a data file others on the machine may read gets 0666 & ~umask
    p = write_text(tmp_path / "a.txt", "x")
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(p.stat().st_mode) == FILE_MODE == 0o666 & ~umask


def test_a_failed_write_leaves_nothing(tmp_path):
    def boom(tmp):
        open(tmp, "w").write("half")
        raise RuntimeError("disk full")

    try:
        atomic_write(tmp_path / "b.bin", boom)
    except RuntimeError:
        pass
    assert list(tmp_path.iterdir()) == []
