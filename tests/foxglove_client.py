"""A Foxglove WebSocket client for tests/loops/foxglove.rs and benches/foxglove.sh.

    foxglove_client.py URL read           # subscribe to every channel, read to the end
    foxglove_client.py URL stall          # subscribe, read nothing until a line on stdin

It connects (retrying while the server is not up yet) with the subprotocol
`foxglove.sdk.v1`, takes `serverInfo` and the `advertise`d channels, and
subscribes to each (`read` first tries the protocol's old name,
`foxglove.websocket.v1`, and notes the HTTP status). Then `read` decodes
every binary messageData frame (opcode 0x01, u32 subscription id LE, u64 log
time LE, JSON payload) until the server closes the connection; `stall`
stops reading: its socket has a 4 KiB receive buffer (SO_RCVBUF, set before
connecting) and the library's queue one frame, so the server's sends to it
back up at once; told to go on, it reads what got through. It prints one
JSON object on stdout: what came.

It runs at nice 19: on the rig's two cores it stands for a viewer on
another machine, and its JSON decoding is not to be counted as the
server's cost to the loop.
"""

import json
import os
import socket
import struct
import sys
import time
from urllib.parse import urlparse

from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

# The Foxglove SDK's name for the protocol; the same messages as
# `foxglove.websocket.v1`, which it does not accept (docs/foxglove.md).
SUBPROTOCOL = "foxglove.sdk.v1"


def open_socket(url, rcvbuf, wait=30.0):
    u = urlparse(url)
    deadline = time.monotonic() + wait
    while True:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        if rcvbuf:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        try:
            s.connect((u.hostname, u.port))
            return s
        except OSError:
            s.close()
            if time.monotonic() > deadline:
                raise
            time.sleep(0.02)


def handshake(ws):
    """serverInfo, then advertise messages until every channel is known."""
    info, channels = None, {}
    while info is None or len(channels) < 4:
        msg = json.loads(ws.recv(timeout=30))
        if msg["op"] == "serverInfo":
            info = msg
        elif msg["op"] == "advertise":
            for c in msg["channels"]:
                channels[c["id"]] = c
    subs = [{"id": i, "channelId": cid} for i, cid in enumerate(sorted(channels))]
    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
    return info, channels, {s["id"]: channels[s["channelId"]]["topic"] for s in subs}


def legacy(url):
    """What a client offering only the protocol's old name gets: the HTTP status."""
    try:
        with connect(url, sock=open_socket(url, 0), subprotocols=["foxglove.websocket.v1"], proxy=None):
            return 101
    except InvalidStatus as e:
        return e.response.status_code


def read(url):
    legacy_status = legacy(url)
    sock = open_socket(url, 0)
    connected = time.time_ns()
    with connect(url, sock=sock, subprotocols=[SUBPROTOCOL], proxy=None, compression=None, max_size=None) as ws:
        info, channels, topics = handshake(ws)
        by_topic = {t: [] for t in topics.values()}
        log_times = {t: [] for t in topics.values()}
        text_ops = []
        try:
            while True:
                frame = ws.recv(timeout=120)
                if isinstance(frame, str):
                    text_ops.append(json.loads(frame)["op"])
                    continue
                assert frame[0] == 0x01, frame[0]
                sub, log_time = struct.unpack_from("<IQ", frame, 1)
                topic = topics[sub]
                by_topic[topic].append(json.loads(frame[13:]))
                log_times[topic].append(log_time)
        except ConnectionClosed:
            pass
    return {
        "subprotocol": ws.subprotocol,
        "legacy_status": legacy_status,
        "server_info": info,
        "channels": list(channels.values()),
        "messages": by_topic,
        "log_times": log_times,
        "text_ops": text_ops,
        "connected_unix_ns": connected,
        "closed_unix_ns": time.time_ns(),
    }


def stall(url):
    """Subscribe, read nothing until a line (or EOF) on stdin, then read what
    is left until the server has gone: what got through."""
    sock = open_socket(url, 4096)
    states = []
    with connect(url, sock=sock, subprotocols=[SUBPROTOCOL], proxy=None, compression=None, max_size=None,
                 max_queue=1) as ws:
        info, channels, topics = handshake(ws)
        rcvbuf = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        sys.stdin.readline()
        try:
            while True:
                frame = ws.recv(timeout=10)
                if isinstance(frame, bytes) and topics[struct.unpack_from("<I", frame, 1)[0]] == "/balloon/state":
                    states.append(json.loads(frame[13:])["n"])
        except (ConnectionClosed, TimeoutError):
            pass
    return {"server_info": info, "channels": list(channels.values()), "rcvbuf": rcvbuf, "states": states}


def main():
    os.nice(19)
    url, mode = sys.argv[1], sys.argv[2]
    out = read(url) if mode == "read" else stall(url)
    json.dump(out, sys.stdout)
    print()


if __name__ == "__main__":
    main()
