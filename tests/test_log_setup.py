"""Log lines carry syslog priorities when stderr is the journal stream systemd announced."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

SCRIPT = (
    "import logging, sys\n"
    "from navd.cli.log_setup import configure_logging\n"
    "configure_logging(False)\n"
    "log = logging.getLogger('navd.test')\n"
    "log.info('hello')\n"
    "log.warning('careful\\nsecond line')\n"
    "log.error('bad')\n"
)


def _run(tmp_path: Path, journal: bool) -> list[str]:
    err = tmp_path / "stderr.txt"
    with err.open("w") as fh:
        env = dict(os.environ)
        env.pop("JOURNAL_STREAM", None)
        if journal:
            st = os.fstat(fh.fileno())
            env["JOURNAL_STREAM"] = f"{st.st_dev}:{st.st_ino}"
        subprocess.run([sys.executable, "-c", SCRIPT], stderr=fh, env=env, check=True, timeout=60)
    return err.read_text().splitlines()


def test_priorities_under_the_journal(tmp_path: Path) -> None:
    lines = _run(tmp_path, journal=True)
    assert lines == ["<6>navd.test: hello", "<4>navd.test: careful", "<4>second line", "<3>navd.test: bad"]


def test_plain_lines_elsewhere(tmp_path: Path) -> None:
    lines = _run(tmp_path, journal=False)
    assert lines == ["INFO navd.test: hello", "WARNING navd.test: careful", "second line", "ERROR navd.test: bad"]


def test_a_journal_stream_of_another_file_is_ignored(tmp_path: Path) -> None:
    from navd.cli.log_setup import stderr_is_journal

    other = tmp_path / "other"
    other.write_text("")
    st = os.stat(other)
    with (tmp_path / "mine").open("w") as fh:
        assert not stderr_is_journal(fh, {"JOURNAL_STREAM": f"{st.st_dev}:{st.st_ino}"})
        mine = os.fstat(fh.fileno())
        assert stderr_is_journal(fh, {"JOURNAL_STREAM": f"{mine.st_dev}:{mine.st_ino}"})
        assert not stderr_is_journal(fh, {"JOURNAL_STREAM": "garbage"})
