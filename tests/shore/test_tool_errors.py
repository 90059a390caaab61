"""The tools' answers to what cannot work: a message and an exit status, never a traceback or a
loop (a review's list: `usv watch --period 0` printed forever, `usv log summary` of a text file
exited 0, missing files and bad key expressions gave tracebacks). In process, no router: each
case fails before a session would be opened."""

from __future__ import annotations

import json

import pytest

from services.monitor import logtool
from usv import cli, procs
from usv.shore import gateway, pki, plan, status, views, watch


def _exit(fn, argv: list[str]) -> int:
    try:
        return fn(argv)
    except SystemExit as exc:  # argparse's usage errors
        return int(exc.code or 0)


@pytest.mark.parametrize("argv", [["--period", "0"], ["--period", "-5"],
                                  ["--duration", "-1"]])
def test_watch_refuses_a_period_it_cannot_keep(argv, capsys) -> None:
    assert _exit(watch.main, argv) == 2
    assert "must be" in capsys.readouterr().err


TO = ["--to", "50,-4"]
BAD_NUMBERS = [
    (watch.main, ["--period", "inf"]), (watch.main, ["--period", "1e12"]),
    (watch.main, ["--period", "nan"]), (watch.main, ["--duration", "nan"]),
    (watch.main, ["--alerts", "-1", "--duration", "0.3"]),
    (watch.main, ["--alerts", "two", "--duration", "0.3"]),
    (status.main, ["--wait", "inf"]), (status.main, ["--wait", "1e12"]),
    (plan.main, [*TO, "--timeout", "-1"]), (plan.main, [*TO, "--timeout", "nan"]),
    (plan.main, [*TO, "--timeout", "inf"]), (plan.main, [*TO, "--timeout", "0"]),
    (plan.main, [*TO, "--lambda", "1.5"]), (plan.main, [*TO, "--lambda", "nan"])]


@pytest.mark.parametrize("main, argv", BAD_NUMBERS,
                         ids=[f"{m.__module__.rsplit('.')[-1]} {' '.join(a)}"
                              for m, a in BAD_NUMBERS])
def test_numbers_out_of_range_are_usage_errors(router: str, main, argv, capsys) -> None:
    """Against a real router: they were OverflowError / ValueError tracebacks once connected
    (inf, 1e12 overflow Event.wait and Zenoh's timeouts), or a watch showing no alerts."""
    assert _exit(main, [*argv, "-e", router]) == 2
    err = capsys.readouterr().err
    assert "must be" in err and "Traceback" not in err


@pytest.mark.parametrize("ns", ["a#b", "a?b", "boat//1", "boat/*", "**"])
@pytest.mark.parametrize("main, argv", [(status.main, ["--wait", "0"]),
                                        (plan.main, [*TO, "--timeout", "1"]),
                                        (watch.main, ["--duration", "0.3"])],
                         ids=["status", "plan", "watch"])
def test_a_namespace_that_is_no_key_prefix(router: str, main, argv, ns: str, capsys) -> None:
    """It was a zenoh.ZError traceback at the first key; a wildcard was taken (a plan request to
    every vessel's planner)."""
    assert _exit(main, [*argv, "-e", router, "--namespace", ns]) == 2
    err = capsys.readouterr().err
    assert f"namespace {ns!r} is not a key prefix" in err, err


def test_no_alerts_kept_for_0() -> None:
    s = views.WatchState(max_alerts=0)
    for _ in range(100):
        s.on("alerts", {"stamp_ns": 0, "level": "warning", "kind": "k", "reason": "r"}, 0.0)
    assert s.alerts == [] and views.render_watch(s, 0.0)[-1] == "alerts       none"


def test_a_zenoh_config_missing_or_malformed_is_a_usage_error(tmp_path, capsys) -> None:
    """It was "cannot connect ... refused or unreachable", exit 5; and Zenoh's parse error
    quotes the offending line, which can be the password's."""
    bad = tmp_path / "bad.json5"
    bad.write_text('{\n  transport: {auth: {usrpwd: {user: "u", password: "s3cretPW" x}}}\n}\n')
    unknown = tmp_path / "unknown.json5"
    unknown.write_text('{mode_typo: "client"}\n')
    for f, why in ((tmp_path / "none.json5", "No such file"), (bad, "line 2, column"),
                   (unknown, "line 1, column 2: unknown field `mode_typo`")):
        for main, argv in ((status.main, ["--wait", "0"]), (plan.main, TO),
                           (watch.main, ["--duration", "0"])):
            assert _exit(main, [*argv, "--zenoh-config", str(f)]) == 2
            err = capsys.readouterr().err
            assert f"Zenoh config {f} not usable: {why}" in err, err
            assert "s3cretPW" not in err and "cannot connect" not in err


TOOLS = [(status.main, ["--wait", "0"]), (plan.main, TO), (watch.main, ["--duration", "0"])]


def test_a_missing_tls_file_is_a_usage_error(tmp_path, monkeypatch, capsys) -> None:
    """Zenoh reads them only when it connects: a missing --ca was "cannot connect ... refused
    or unreachable", exit 5, as if the vessel were down."""
    ca, cert, key = (tmp_path / n for n in ("ca.pem", "client.pem", "client.key"))
    ep = f"tls/127.0.0.1:{procs.free_port()}"  # nothing there: never reached
    tls = tmp_path / "mtls.json5"  # a client config naming a certificate and key for mTLS
    tls.write_text(json.dumps({"transport": {"link": {"tls": {
        "connect_certificate": str(cert), "connect_private_key": str(key)}}}}))
    cases = [(["--ca", str(ca)], {}, f"CA certificate {ca}: No such file"),
             (["--ca", str(tmp_path)], {}, f"CA certificate {tmp_path}: Is a directory"),
             ([], {"USV_SHORE_CA": str(ca)}, f"CA certificate {ca}: No such file"),
             (["--zenoh-config", str(tls)], {}, f"client certificate {cert}: No such file")]
    for argv, env, why in cases:
        for name, value in env.items():
            monkeypatch.setenv(name, value)
        for main, tool_argv in TOOLS:
            assert _exit(main, [*tool_argv, "-e", ep, *argv]) == 2
            err = capsys.readouterr().err
            assert why in err and len(err.splitlines()) == 1, err
            assert "cannot connect" not in err
        for name in env:
            monkeypatch.delenv(name)
    cert.write_bytes(pki.make_ca().cert_pem)  # the next file named: the key
    assert _exit(status.main, ["--wait", "0", "-e", ep, "--zenoh-config", str(tls)]) == 2
    assert f"client private key {key}: No such file" in capsys.readouterr().err


def test_the_gateway_names_a_missing_server_key(tmp_path) -> None:
    """It was Zenoh's "Invalid TLS private key file: No such file", without the path."""
    from tests.shore.conftest import make_keys

    make_keys(tmp_path / "k", procs.free_port())
    (tmp_path / "k" / "server.key").unlink()
    with pytest.raises(ValueError, match=f"server private key {tmp_path / 'k' / 'server.key'}: "
                                         "No such file"):
        gateway.gateway_config(str(tmp_path / "k" / "router-shore.json5"), "0123456789abcdef",
                               [f"tcp/127.0.0.1:{procs.free_port()}"])


def test_status_refuses_bad_arguments(capsys) -> None:
    assert _exit(status.main, ["--wait", "-1"]) == 2
    assert _exit(status.main, ["-e", "bogus:x"]) == 2
    assert "is not a Zenoh endpoint" in capsys.readouterr().err
    # a protocol Zenoh lacks, or an IP one without a port: was exit 5, "cannot connect"
    assert _exit(status.main, ["-e", "foo/127.0.0.1:1", "--wait", "1"]) == 2
    assert "protocol 'foo' is not one of" in capsys.readouterr().err
    assert _exit(status.main, ["-e", "tcp/127.0.0.1", "--wait", "1"]) == 2
    assert "tcp takes HOST:PORT" in capsys.readouterr().err


def test_log_summary_says_what_is_not_a_recording(tmp_path, capsys) -> None:
    text = tmp_path / "planner.log"
    text.write_text("INFO planner ready\n")
    assert logtool.main(["summary", str(text)]) == 1
    assert "not a readable MCAP recording" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert logtool.main(["summary", str(tmp_path / "empty")]) == 2
    assert "no .mcap files" in capsys.readouterr().err


def test_log_replay_refuses_a_key_that_is_not_an_expression(capsys) -> None:
    assert logtool.main(["replay", "x.mcap", "--keys", "usv/a*"]) == 2
    assert "not a key expression" in capsys.readouterr().err


def test_a_missing_file_is_a_message_and_status_2(tmp_path, capsys) -> None:
    assert cli.main(["log", "summary", str(tmp_path / "none.mcap")]) == 2
    assert cli.main(["log", "recover", str(tmp_path / "none.mcap"), str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("usv log: [Errno 2] No such file or directory") == 2


def test_ctrl_c_in_a_tool_is_status_130_without_a_traceback(monkeypatch) -> None:
    def interrupted(argv: list[str]) -> int:
        raise KeyboardInterrupt

    monkeypatch.setattr(status, "main", interrupted)
    assert cli.main(["status"]) == 130
