#!/usr/bin/env python3
"""Drives loopvla's policy server (around the fake policy, tests/serve/fake_policy.h) with a
client written like the StarVLA authors' (deployment/model_server/tools/websocket_policy_client.py
and the LIBERO ModelClient): websockets with compression off and no size limit, msgpack with
msgpack_numpy arrays. Every reply value is checked exactly against the fake policy's formula,
computed here independently from the bytes sent.

Debian 12 ships websockets 10.4 (no sync client), so the client is asyncio; python3-msgpack-numpy
is upstream lebedov/msgpack-numpy, whose wire form (b"nd", b"type", b"kind") is NOT the one the
authors' vendored msgpack_numpy.py uses, so that form is written out below.

Usage: check_policy_server.py --server PATH/fake_policy_server
"""
import argparse
import asyncio
import functools
import os
import signal
import subprocess
import sys
import tempfile
import traceback

import msgpack
import numpy as np
import websockets

HEIGHT, WIDTH = 12, 16  # the frame size the fake server is told to expect
CHUNK, DIM = 8, 7


# --- msgpack_numpy as the authors' clients speak it: arrays are maps with bytes keys --------------
def encode_numpy(obj):
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind in ("V", "O", "c"):
            raise ValueError(f"cannot send dtype {obj.dtype}")
        return {b"__ndarray__": True, b"data": obj.tobytes(), b"dtype": obj.dtype.str, b"shape": obj.shape}
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    return obj


def decode_numpy(obj):
    if b"__ndarray__" in obj:
        return np.ndarray(buffer=obj[b"data"], dtype=np.dtype(obj[b"dtype"]), shape=obj[b"shape"])
    if b"__npgeneric__" in obj:
        return np.dtype(obj[b"dtype"]).type(obj[b"data"])
    return obj


packb = functools.partial(msgpack.packb, default=encode_numpy)
unpackb = functools.partial(msgpack.unpackb, object_hook=decode_numpy)


# --- the fake policy's numbers, independently --------------------------------------------------
def expected_actions(images, lang):
    s0 = int(images[0].astype(np.uint64).sum())
    s1 = int(images[1].astype(np.uint64).sum())
    lang_sum = sum(lang.encode("utf-8"))
    out = np.empty((CHUNK, DIM), np.float32)
    for t in range(CHUNK):
        for j in range(DIM):
            key = s0 + 3 * s1 + 7 * lang_sum + 11 * t + 13 * j
            out[t, j] = np.float32((key % 1000) / 1000.0 - 0.5)
    return out, lang_sum % 8 + 1


def frames(seed, height=HEIGHT, width=WIDTH):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (height, width, 3), dtype=np.uint8) for _ in range(2)]


def libero_request(images, lang, **extra):
    # What LIBERO's ModelClient.step sends (model2libero_interface.py), plus optional fields.
    request = {"examples": [{"image": images, "lang": lang}], "do_sample": False, "use_ddim": True, "num_ddim_steps": 10}
    request.update(extra)
    return request


def check(condition, what):
    if not condition:
        raise AssertionError(what)


def check_inference(reply, examples, request_id="default"):
    check(reply.get("status") == "ok" and reply.get("ok") is True, f"not ok: {reply}")
    check(reply["type"] == "inference_result", f"type {reply['type']}")
    check(reply["request_id"] == request_id, f"request_id {reply['request_id']!r}, sent {request_id!r}")
    data = reply["data"]
    actions = data["normalized_actions"]
    check(isinstance(actions, np.ndarray) and actions.dtype == np.float32, f"normalized_actions is {type(actions)}")
    check(actions.shape == (len(examples), CHUNK, DIM), f"normalized_actions shape {actions.shape}")
    for b, (images, lang) in enumerate(examples):
        want, iterations = expected_actions(images, lang)
        check(np.array_equal(actions[b], want), f"example {b}: actions differ, max {np.abs(actions[b] - want).max()}")
        check(np.array_equal(data["unnormalized_actions"][b], 2 * want), f"example {b}: unnormalized_actions differ")
        check(data["iterations_run"].dtype == np.int32 and data["iterations_run"][b] == iterations, "iterations_run")
        want_p = np.float32(1.0) / np.arange(2, 5, dtype=np.float32)
        check(np.array_equal(data["halting_p"][b], want_p), f"halting_p {data['halting_p'][b]}")
    check(isinstance(data["forward_time"], float) and 0 <= data["forward_time"] < 10, f"forward_time {data['forward_time']}")
    check(data["overlap"].tolist() == [0], "two inferences overlapped inside the handler")
    return actions


class Server:
    def __init__(self, binary):
        self.log = tempfile.TemporaryFile(mode="w+")
        self.process = subprocess.Popen(
            [binary, "--host", "127.0.0.1", "--port", "0", "--height", str(HEIGHT), "--width", str(WIDTH), "--delay-ms", "5"],
            stdout=subprocess.PIPE, stderr=self.log, text=True)
        line = self.process.stdout.readline()
        if not line.startswith("listening on "):
            raise RuntimeError(f"server did not start: {line!r}\n{self.logs()}")
        self.uri = f"ws://127.0.0.1:{int(line.split()[-1])}"

    def logs(self):
        self.log.seek(0)
        return self.log.read()

    def rss_kib(self):
        with open(f"/proc/{self.process.pid}/status") as status:
            for line in status:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
        raise RuntimeError("no VmRSS")

    def stop(self):
        self.process.send_signal(signal.SIGTERM)
        return self.process.wait(timeout=20)


def connect(uri, **keepalive):
    # As websocket_policy_client.py: compression off, no size limit, keepalive pings.
    options = {"ping_interval": 20, "ping_timeout": 20}
    options.update(keepalive)
    return websockets.connect(uri, compression=None, max_size=None, open_timeout=30, **options)


async def ask(ws, message):
    await ws.send(message if isinstance(message, (bytes, str)) else packb(message))
    reply = await ws.recv()
    check(isinstance(reply, bytes), f"server answered text: {reply!r}")
    return unpackb(reply)


# --- tests ---------------------------------------------------------------------------------------
async def metadata_on_connect(server):
    async with connect(server.uri) as ws:
        metadata = unpackb(await ws.recv())
        check(metadata == {"env": "fake", "server": "loopvla", "views": 2, "image_height": HEIGHT,
                           "image_width": WIDTH, "action_chunk": CHUNK, "action_dim": DIM,
                           "address_sanitizer": metadata.get("address_sanitizer")}, f"metadata {metadata}")
        check(isinstance(metadata["address_sanitizer"], bool), "metadata lacks address_sanitizer")


async def ping(server):
    async with connect(server.uri) as ws:
        await ws.recv()
        reply = await ask(ws, {"type": "ping", "request_id": "p-1"})
        check(reply == {"status": "ok", "ok": True, "type": "ping", "request_id": "p-1"}, f"ping reply {reply}")
        reply = await ask(ws, {"type": "ping"})
        check(reply == {"status": "ok", "ok": True, "type": "ping", "request_id": "default"}, f"ping reply {reply}")


async def infer_exact(server):
    async with connect(server.uri) as ws:
        await ws.recv()
        images = frames(1)
        check_inference(await ask(ws, libero_request(images, "put the black bowl on the plate")),
                        [(images, "put the black bowl on the plate")])
        batch = [(frames(2), "open the top drawer"), (frames(3), "turn on the stove")]
        request = {"type": "predict_action", "examples": [{"image": i, "lang": l} for i, l in batch]}
        check_inference(await ask(ws, request), batch)


async def request_id_echoed(server):
    async with connect(server.uri) as ws:
        await ws.recv()
        images = frames(4)
        for request_id in ["req-17", 17, b"raw-id", [1, "two"]]:
            check_inference(await ask(ws, libero_request(images, "stack", request_id=request_id)),
                            [(images, "stack")], request_id)


async def repeated_requests_identical(server):
    async with connect(server.uri) as ws:
        await ws.recv()
        images = frames(5)
        message = packb(libero_request(images, "wipe the table"))
        first = None
        for _ in range(20):
            actions = check_inference(await ask(ws, message), [(images, "wipe the table")])
            first = actions if first is None else first
            check(actions.tobytes() == first.tobytes(), "a repeated request gave other bits")


async def two_concurrent_connections(server):
    async def client(seed, count):
        async with connect(server.uri) as ws:
            await ws.recv()
            for i in range(count):
                images = frames(seed * 100 + i)
                check_inference(await ask(ws, libero_request(images, f"task {seed} {i}")), [(images, f"task {seed} {i}")])
    await asyncio.gather(client(1, 15), client(2, 15))


def malformed_cases():
    good = frames(6)
    lie = {b"__ndarray__": True, b"data": bytes(10), b"dtype": "|u1", b"shape": [HEIGHT, WIDTH, 3]}
    shape_lie = {b"__ndarray__": True, b"data": good[0].tobytes(), b"dtype": "|u1", b"shape": [HEIGHT, WIDTH, 4]}
    dtype_lie = {b"__ndarray__": True, b"data": good[0].tobytes(), b"dtype": "<f4", b"shape": [HEIGHT, WIDTH, 3]}
    return [
        (b"\xc1\x00", "message is not msgpack"),
        ("text, not msgpack", "message is not msgpack"),
        (packb([1, 2]), "message is a msgpack array, not a map"),
        (packb({"request_id": 3}), "message has no 'examples'"),
        (packb({"examples": {"image": good}}), "'examples' is a map, not a list"),
        (packb({"examples": []}), "'examples' is empty"),
        (packb({"examples": [{"lang": "x"}]}), "examples[0] has no 'image'"),
        (packb({"examples": [{"image": good}]}), "examples[0] has no 'lang'"),
        (packb({"examples": [{"image": good, "lang": 5}]}), "examples[0].lang is a positive integer, not a string"),
        (packb({"examples": [{"image": good[0], "lang": "x"}]}), "examples[0].image is a ndarray, not a list"),
        (packb(libero_request([good[0]], "x")), "examples[0].image has 1 images, the policy needs 2"),
        (packb(libero_request([good[0], good[1].astype(np.float32)], "x")), "examples[0].image[1] has dtype '<f4', the policy needs uint8"),
        (packb(libero_request([good[0][:, :, 0], good[1]], "x")), "examples[0].image[0] has shape [12,16], the policy needs H x W x 3"),
        (packb(libero_request(frames(7, HEIGHT + 1, WIDTH), "x")), "examples[0].image[0] is 13x16 (HxW), the policy needs 12x16"),
        (packb(libero_request([good[0], lie], "x")), "examples[0].image[1]: ndarray data has 10 bytes, but dtype '|u1' and shape [12,16,3] need 576"),
        (packb(libero_request([shape_lie, good[1]], "x")), "examples[0].image[0]: ndarray data has 576 bytes, but dtype '|u1' and shape [12,16,4] need 768"),
        (packb(libero_request([dtype_lie, good[1]], "x")), "examples[0].image[0]: ndarray data has 576 bytes, but dtype '<f4' and shape [12,16,3] need 2304"),
        (packb(libero_request([good[0], "a picture"], "x")), "examples[0].image[1] is a str, not an ndarray"),
        (packb(libero_request(good, "raise")), "fake policy refuses the instruction 'raise'"),
        (packb({"type": "reset", "request_id": "r"}), "Unsupported message type 'reset'"),
    ]


async def malformed_messages(server):
    async with connect(server.uri) as ws:
        await ws.recv()
        images = frames(8)
        for message, expected in malformed_cases():
            reply = await ask(ws, message)
            check(reply.get("status") == "error" and reply.get("ok") is False, f"{expected!r}: not an error reply: {reply}")
            check(expected in reply["error"]["message"], f"error {reply['error']['message']!r} lacks {expected!r}")
            check("request_id" in reply and "type" in reply, f"error reply lacks fields: {reply}")
            # The next good request on the same connection still works.
            check_inference(await ask(ws, libero_request(images, "after an error")), [(images, "after an error")])


async def keepalive_pings(server):
    async with connect(server.uri, ping_interval=0.1, ping_timeout=1) as ws:
        await ws.recv()
        pong = await ws.ping(b"keepalive")
        await asyncio.wait_for(pong, timeout=5)
        await asyncio.sleep(1.5)  # about 15 keepalive pings; an unanswered one would close the connection
        images = frames(9)
        check_inference(await ask(ws, libero_request(images, "still there")), [(images, "still there")])


async def survives_abrupt_disconnect(server):
    ws = await connect(server.uri)
    await ws.recv()
    await ws.send(packb(libero_request(frames(10), "gone")))
    ws.transport.abort()  # no close frame, reply unread
    await asyncio.sleep(0.2)
    async with connect(server.uri) as again:
        await again.recv()
        images = frames(11)
        check_inference(await ask(again, libero_request(images, "back")), [(images, "back")])


async def no_memory_growth(server):
    async with connect(server.uri) as ws:
        sanitized = unpackb(await ws.recv())["address_sanitizer"]
        images = frames(12)
        message = packb(libero_request(images, "steady"))
        for _ in range(30):
            await ask(ws, message)
        before = server.rss_kib()
        for _ in range(200):
            await ws.send(message)
            await ws.recv()
        after = server.rss_kib()
        if sanitized:  # AddressSanitizer keeps freed blocks in quarantine: RSS says nothing here
            print(f"  server RSS {before} KiB -> {after} KiB (AddressSanitizer build: not bounded)")
            return
        check(after - before <= 256, f"server RSS grew {after - before} KiB over 200 requests ({before} -> {after} KiB)")
        print(f"  server RSS {before} KiB -> {after} KiB over 200 requests")


TESTS = [metadata_on_connect, ping, infer_exact, request_id_echoed, repeated_requests_identical,
         two_concurrent_connections, malformed_messages, keepalive_pings, survives_abrupt_disconnect, no_memory_growth]


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--server", required=True)
    args = parser.parse_args()
    for name in ("HTTP_PROXY", "http_proxy", "HTTPS_PROXY", "https_proxy", "ALL_PROXY", "all_proxy"):
        os.environ.pop(name, None)  # as the authors' client: never through a proxy
    server = Server(args.server)
    failures = 0
    try:
        for test in TESTS:
            try:
                asyncio.run(asyncio.wait_for(test(server), timeout=60))
                print(f"PASS {test.__name__}")
            except Exception:
                failures += 1
                print(f"FAIL {test.__name__}\n{traceback.format_exc()}")
            if server.process.poll() is not None:
                print(f"server exited with {server.process.returncode}")
                failures += 1
                break
    finally:
        code = server.stop() if server.process.poll() is None else server.process.returncode
    if code != 0:
        print(f"server did not shut down cleanly on SIGTERM: exit {code}")
        failures += 1
    if failures:
        print("server log:\n" + server.logs())
        return 1
    print(f"all {len(TESTS)} policy server client tests passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
