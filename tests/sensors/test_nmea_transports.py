"""NMEA over UDP, TCP and a serial port (a pseudo-terminal: a real tty pyserial opens), on
loopback only; a device or connection that goes away is retried and reported degraded."""

from __future__ import annotations

import errno
import os
import pty
import socket
import threading
import time

from driver_harness import Collected, Running

from services.sensors.drivers.line_sources import UdpSource, _Splitter
from services.sensors.drivers.nmea import NmeaDriver
from services.sensors.drivers.nmea_decode import NmeaDecoder
from services.sensors.settings import SensorsSettings
from usv import procs
from usv.procs import wait_until

RMC = "$GPRMC,094737,A,5251.0093,N,00518.8170,E,5.6,230.5,200818,1.4,E,A*1F"
RMC2 = "$GPRMC,094738,A,5251.0084,N,00518.8149,E,5.8,235.1,200818,1.4,E,A*13"
RMC3 = "$GPRMC,094739,A,5251.0073,N,00518.8130,E,5.7,229.9,200818,1.4,E,A*1E"
HDG = "$SDHDG,229.8,,,1.3,E*36"


def test_udp() -> None:
    port = procs.free_port()
    col = Collected(SensorsSettings(driver="nmea", nmea_source=f"udp:127.0.0.1:{port}"))
    r = Running(NmeaDriver(col.ctx), col)
    assert wait_until(lambda: "running" in col.states, 5.0)  # bound: datagrams are not lost
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        def send() -> bool:
            for line in (RMC, HDG, "not nmea", RMC2, RMC3):
                tx.sendto((line + "\r\n").encode(), ("127.0.0.1", port))
            return len(col.of("gps")) >= 2 and bool(col.of("compass"))
        assert wait_until(send, 5.0, 0.2)
    assert r.close() < 2.0  # the 2 s stop budget
    assert col.rejected["nmea: not a sentence"] >= 1
    assert col.of("compass")[0]["heading_deg"] == 229.8


def test_a_silent_udp_source_is_reported_degraded_until_data_comes() -> None:
    port = procs.free_port()
    col = Collected(SensorsSettings(driver="nmea", nmea_source=f"udp:127.0.0.1:{port}",
                                    idle_timeout_s=0.5))
    drv = NmeaDriver(col.ctx)
    r = Running(drv, col)
    assert wait_until(lambda: "running" in col.states, 5.0)
    assert wait_until(lambda: col.ctx.state == "degraded", 5.0)  # nothing sent yet
    assert "no data for 0.5 s" in col.ctx.status["error"] and drv.silences == 1
    assert drv.link.reconnects == 0  # a listener: nothing to reopen
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        def send() -> bool:
            tx.sendto((RMC + "\r\n").encode(), ("127.0.0.1", port))
            return col.ctx.state == "running"
        assert wait_until(send, 5.0, 0.1)
    assert drv.lines >= 1 and col.ctx.status == {}
    assert wait_until(lambda: col.ctx.state == "degraded", 5.0)  # silent again
    assert drv.silences == 2 and drv.details()["silences"] == 2
    assert r.close() < 2.0


def test_tcp_reconnects_after_the_server_goes() -> None:
    srv = socket.create_server(("127.0.0.1", 0))
    port = srv.getsockname()[1]
    col = Collected(SensorsSettings(driver="nmea", nmea_source=f"tcp:127.0.0.1:{port}"))
    drv = NmeaDriver(col.ctx)
    r = Running(drv, col)
    conn, _ = srv.accept()
    conn.sendall(f"{RMC}\r\n{HDG}\r\n$GPRMC,09".encode())  # a line split across writes
    conn.sendall(f"4738,A,5251.0084,N,00518.8149,E,5.8,235.1,200818,1.4,E,A*13\r\n{RMC3}\r\n"
                 .encode())
    assert wait_until(lambda: len(col.of("gps")) >= 2, 5.0)
    conn.close()  # the other end goes away
    assert wait_until(lambda: "degraded" in col.states, 5.0)
    conn, _ = srv.accept()  # the driver comes back by itself
    assert wait_until(lambda: col.states[-1] == "running", 5.0)
    assert drv.link.reconnects == 1
    conn.close()
    srv.close()
    assert r.close() < 2.0  # the 2 s stop budget


def test_serial_device_that_disappears_is_retried() -> None:
    master, slave = pty.openpty()
    path = os.ttyname(slave)
    col = Collected(SensorsSettings(driver="nmea", nmea_source=f"serial:{path}", nmea_baud=4800,
                                  retry_max_s=0.5))
    drv = NmeaDriver(col.ctx)
    r = Running(drv, col)
    writer = threading.Thread(target=lambda: [os.write(master, (ln + "\r\n").encode()) or
                                              time.sleep(0.05) for ln in (RMC, HDG, RMC2, RMC3)],
                              daemon=True)
    # write once the port is open (opening it may flush what was written before: a race)
    assert wait_until(lambda: "running" in col.states, 5.0)
    writer.start()
    assert wait_until(lambda: len(col.of("gps")) >= 2, 5.0)
    os.close(slave)
    os.close(master)  # the device is gone: reads fail, reopening fails
    assert wait_until(lambda: col.ctx.state == "degraded", 5.0)
    assert "error" in col.ctx.status and "retry_in_s" in col.ctx.status
    time.sleep(1.5)
    assert col.ctx.status.get("attempts", 0) >= 2  # kept trying, with back-off
    assert r.close() < 2.0  # and still stops within the 2 s budget


def test_a_silent_tcp_peer_is_reconnected() -> None:
    # the peer keeps the connection open but sends nothing (half-open, hung gateway)
    srv = socket.create_server(("127.0.0.1", 0))
    srv.settimeout(10.0)
    port = srv.getsockname()[1]
    col = Collected(SensorsSettings(driver="nmea", nmea_source=f"tcp:127.0.0.1:{port}",
                                  idle_timeout_s=0.5))
    drv = NmeaDriver(col.ctx)
    r = Running(drv, col)
    conn, _ = srv.accept()
    assert wait_until(lambda: drv.source._sock is not None, 5.0)
    sock = drv.source._sock
    assert sock is not None and sock.getsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE)
    conn.sendall(f"{RMC}\r\n{RMC2}\r\n".encode())
    assert wait_until(lambda: len(col.of("gps")) >= 1, 5.0)
    conn2, _ = srv.accept()  # silence: the driver drops the connection and comes back
    assert drv.idle_timeouts >= 1
    assert "degraded" in col.states
    assert wait_until(lambda: col.states[-1] == "running", 5.0)
    assert r.close() < 2.0  # the 2 s stop budget
    for c in (conn, conn2, srv):
        c.close()


def test_a_silent_serial_line_is_reopened() -> None:
    master, slave = pty.openpty()
    path = os.ttyname(slave)
    col = Collected(SensorsSettings(driver="nmea", nmea_source=f"serial:{path}",
                                  idle_timeout_s=0.5, retry_max_s=0.5))
    drv = NmeaDriver(col.ctx)
    r = Running(drv, col)
    assert wait_until(lambda: "running" in col.states, 5.0)
    os.write(master, f"{RMC}\r\n".encode())  # then nothing
    assert wait_until(lambda: drv.link.reconnects >= 1, 10.0)
    assert drv.idle_timeouts >= 1 and "degraded" in col.states
    assert r.close() < 2.0
    os.close(slave)
    os.close(master)


def test_binary_ahead_of_a_sentence_does_not_cost_it() -> None:
    # a u-blox receiver interleaving UBX with NMEA: binary, then an RMC, on one "line"; and a
    # long binary run with no line end at all before the next one
    ubx = b"\xb5\x62\x01\x07\x5c\x00" + bytes(range(0x20, 0x24)) + b"\x00\xff*\x2c"
    split = _Splitter()
    lines = split.feed(ubx + RMC.encode() + b"\r\n", 0.0)
    lines += split.feed(b"\xb5\x62" + b"\x00" * 5000 + RMC2[:30].encode(), 1.0)
    lines += split.feed(RMC2[30:].encode() + b"\r\n" + RMC3.encode() + b"\r\n", 1.0)
    d = NmeaDecoder()
    out = [m for recv_s, ln in lines for t, m in d.feed(ln, recv_s) if t.name == "gps"]
    out += [m for t, m in d.flush() if t.name == "gps"]
    assert [round(m["lat_deg"], 6) for m in out] == [52.850155, 52.85014, 52.850122]
    assert d.resynced == 1  # the long run was cut by the splitter


def test_a_printable_sentence_with_a_dollar_inside_is_left_whole() -> None:
    # as gofree-merrimac.log's $SDVLW: its checksum covers the inner $, so it is one sentence
    rejected: list[str] = []
    d = NmeaDecoder(reject=lambda what, why: rejected.append(what))
    d.feed("$SDVLW,$SDVLW,,N,322.0,N,$SDVLW,$SDVLW,,N,322.0,N,2328.9,N,$SDVLW,$SDVLW,,N,322.0,"
           "N,$SDVLW,$SDVLW,,N,322.0,N,2328.9,N,2315.4,N*59", 0.0)
    assert rejected == [] and d.resynced == 0 and d.ignored["VLW"] == 1


def test_a_second_listener_on_the_udp_port_is_refused() -> None:
    port = procs.free_port()
    first = UdpSource(f"127.0.0.1:{port}")
    first.open()  # as the first sensors service would
    col = Collected(SensorsSettings(driver="nmea", nmea_source=f"udp:127.0.0.1:{port}",
                                  retry_max_s=0.5))
    drv = NmeaDriver(col.ctx)
    r = Running(drv, col)
    try:
        assert wait_until(lambda: col.ctx.state == "degraded", 5.0)
        assert os.strerror(errno.EADDRINUSE) in col.ctx.status["error"]
        first.close()  # the port is free again: the second one takes it
        assert wait_until(lambda: col.states[-1] == "running", 5.0)
    finally:
        first.close()
        assert r.close() < 2.0


def test_a_serial_port_another_process_reads_is_refused_not_shared() -> None:
    # a second sensors process on the same device (a copy-pasted instance) used to open it
    # too: the two split the bytes between them, both "running", each with half-sentences
    master, slave = pty.openpty()
    path = os.ttyname(slave)
    settings = SensorsSettings(driver="nmea", nmea_source=f"serial:{path}", retry_max_s=0.5)
    first, second = Collected(settings), Collected(settings)
    r1 = Running(NmeaDriver(first.ctx), first)
    assert wait_until(lambda: "running" in first.states, 5.0)
    r2 = Running(NmeaDriver(second.ctx), second)
    assert wait_until(lambda: second.ctx.status.get("attempts", 0) >= 2, 5.0)
    assert "running" not in second.states and "lock" in second.ctx.status["error"]
    assert r1.close() < 2.0  # the first lets go: the second takes the port by itself
    assert wait_until(lambda: "running" in second.states, 5.0)
    os.write(master, f"{RMC}\r\n{RMC2}\r\n{RMC3}\r\n".encode())
    assert wait_until(lambda: len(second.of("gps")) >= 2, 5.0)
    assert r2.close() < 2.0
    os.close(slave)
    os.close(master)
