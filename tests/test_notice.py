"""Slow work says what it is doing; fast work says nothing."""

from __future__ import annotations

import time

from l1fmu.notice import announce_if_slow


def test_a_block_still_running_after_the_delay_is_announced_once(capsys):
    with announce_if_slow("compiling ...", after_s=0.05):
        time.sleep(1.0)
    assert capsys.readouterr().err == "compiling ...\n"


def test_a_block_done_before_the_delay_says_nothing(capsys):
    with announce_if_slow("compiling ...", after_s=5.0):
        pass
    time.sleep(0.1)
    assert capsys.readouterr().err == ""
