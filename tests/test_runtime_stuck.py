"""A service whose shutdown hangs says where: every thread's stack in its log once it is still
stopping STUCK_STACKS_S after the signal (usv/runtime.py). One such hang was seen in CI and not
reproduced; this is what would show its cause next time."""

from __future__ import annotations

import signal
import textwrap

from usv import procs

STUCK = textwrap.dedent("""
    import logging, sys, time
    from usv.runtime import ServiceRuntime
    from usv.session import ZenohSettings
    logging.basicConfig(level=logging.INFO)

    def closing_forever():
        time.sleep(4.0)  # a close that does not return: what a hang looks like

    with ServiceRuntime("stuck", ZenohSettings(connect=[sys.argv[1]])) as rt:
        rt.ready()
        while not rt.stop.is_set():
            rt.wait(0.05)
        closing_forever()
""")


def _log_of_sigterm(script: str, router: str, tmp_path) -> str:
    """Run ``script`` as a process, SIGTERM it once it is up; its log after it exited."""
    path, log = tmp_path / "svc.py", tmp_path / "svc.log"
    path.write_text(script)
    p = procs.spawn([str(path), router], log=log)
    try:
        assert procs.wait_until(lambda: "stuck: up" in log.read_text(), 20), log.read_text()
        p.send_signal(signal.SIGTERM)
        p.wait(10)
    finally:
        procs.stop(p)
    return log.read_text()


def test_a_stuck_shutdown_writes_every_threads_stack(router, tmp_path) -> None:
    text = _log_of_sigterm(STUCK, router, tmp_path)
    assert "SIGTERM, stopping" in text
    assert "most recent call first" in text and "closing_forever" in text, text[-2000:]
    assert "stuck: stopped" in text  # only a report: the service still stops by itself


def test_a_clean_shutdown_writes_no_stacks(router, tmp_path) -> None:
    text = _log_of_sigterm(STUCK.replace("time.sleep(4.0)", "pass"), router, tmp_path)
    assert "stuck: stopped" in text and "most recent call first" not in text


def test_a_hang_after_the_runtime_closed_writes_every_threads_stack(router, tmp_path) -> None:
    # the runtime closed at once, but the process does not exit (what a thread or an atexit
    # hook that blocks the interpreter's exit looks like): the dump is still due
    text = _log_of_sigterm(STUCK.replace("time.sleep(4.0)", "pass")
                           + "def exiting_forever():\n    time.sleep(2.5)\n\nexiting_forever()\n",
                           router, tmp_path)
    assert "stuck: stopped" in text
    assert "most recent call first" in text and "exiting_forever" in text, text[-2000:]
