"""A Foxglove viewer on the ``websockets`` package, speaking the protocol from its published spec.

``python tests/clients/foxglove_viewer.py ws://HOST:PORT [SECONDS]``: subscribes to every
advertised channel, prints ``subscribed N`` once, then reads (and counts) messages until SECONDS
pass (forever without it) and prints ``{topic: count}`` as JSON. What the stalled-viewer test
stops with SIGSTOP and the bench runs beside the board.
"""

from __future__ import annotations

import asyncio
import json
import struct
import sys
import time
from typing import Any

#: foxglove-sdk's name for the foxglove.websocket.v1 messages (the same protocol).
SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # server binary opcode: subscription id u32, log time u64, payload
CLIENT_MESSAGE_DATA = 0x01  # client binary opcode: client channel id u32, payload


def decode_message(frame: bytes) -> tuple[int, int, bytes]:
    """A server message-data frame as (subscription id, log time ns, payload)."""
    op, sub, log_time = struct.unpack_from("<BIQ", frame)
    assert op == MESSAGE_DATA, op
    return sub, log_time, frame[13:]


def publish_frame(client_channel: int, payload: bytes) -> bytes:
    return struct.pack("<BI", CLIENT_MESSAGE_DATA, client_channel) + payload


async def subscribe_all(ws: Any) -> tuple[dict[str, Any], dict[int, str], list[dict[str, Any]]]:
    """Read serverInfo and the advertisements, subscribe to every channel (subscription id =
    channel id); returns (serverInfo, {subscription id: topic}, the advertised channels)."""
    info = json.loads(await ws.recv())
    assert info["op"] == "serverInfo", info
    channels: list[dict[str, Any]] = []
    while True:
        msg = json.loads(await ws.recv())
        if msg["op"] == "advertise":
            channels = msg["channels"]
            break
    subscriptions = [{"id": c["id"], "channelId": c["id"]} for c in channels]
    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
    return info, {c["id"]: c["topic"] for c in channels}, channels


async def _view(url: str, seconds: float | None) -> None:
    import websockets

    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], proxy=None, max_size=None) as ws:  # type: ignore[arg-type]
        _, topic_of, channels = await subscribe_all(ws)
        print(f"subscribed {len(channels)}", flush=True)
        counts: dict[str, int] = {}
        end = None if seconds is None else time.monotonic() + seconds
        while end is None or time.monotonic() < end:
            try:
                frame = await asyncio.wait_for(ws.recv(), 1.0)
            except asyncio.TimeoutError:
                continue
            except websockets.ConnectionClosed:  # the board stopped: report what came until then
                break
            if isinstance(frame, bytes):
                topic = topic_of[decode_message(frame)[0]]
                counts[topic] = counts.get(topic, 0) + 1
        print(json.dumps(counts), flush=True)


if __name__ == "__main__":
    asyncio.run(_view(sys.argv[1], float(sys.argv[2]) if len(sys.argv) > 2 else None))
