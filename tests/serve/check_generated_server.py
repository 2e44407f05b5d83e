#!/usr/bin/env python3
"""Drives a generated StarVLA runtime's `policy --serve 0` with a client written like the authors'
(the same msgpack-numpy wire form and websocket options as check_policy_server.py) and compares
its replies with what `loopvla run` wrote for the same frames and instruction:

  - metadata on connect names the views and the frame size;
  - frames decoded here from the same PNGs (tests/reference/png_np.py) + the instruction ->
    normalized_actions [1, 8, 7] float32 bit-identical to `loopvla run`'s normalized_actions,
    unnormalized_actions, halting_s / halting_p (first iterations_run entries), iterations_run and
    selected_iteration equal too; identical bits across 20 repeated requests;
  - a malformed message (no examples; wrong dtype; a wrong frame size; not msgpack) -> an error
    reply naming the problem, and the next good request still gets the same numbers.

Usage: check_generated_server.py --policy DIR/build/policy --run-output RUN.safetensors
                                 --image primary.png --image wrist.png --instruction TEXT
"""
import argparse
import asyncio
import os
import signal
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "reference"))
import png_np  # noqa: E402
import safetensors_np  # noqa: E402
from check_policy_server import ask, check, connect, packb, unpackb  # noqa: E402


class PolicyServer:
    def __init__(self, program):
        self.log = tempfile.TemporaryFile(mode="w+")
        self.process = subprocess.Popen([program, "--serve", "0", "--host", "127.0.0.1"], stdout=subprocess.PIPE, stderr=self.log, text=True)
        line = self.process.stdout.readline()  # "serving MODEL on HOST:PORT"
        if not line.startswith("serving "):
            self.log.seek(0)
            raise RuntimeError(f"policy --serve did not start: {line!r}\n{self.log.read()}")
        self.uri = f"ws://127.0.0.1:{int(line.rsplit(':', 1)[1])}"

    def stop(self):
        self.process.send_signal(signal.SIGTERM)
        return self.process.wait(timeout=30)


def request(images, lang):
    return {"examples": [{"image": images, "lang": lang}], "do_sample": False, "use_ddim": True, "num_ddim_steps": 10}


def check_against_run(reply, want):
    check(reply.get("status") == "ok" and reply.get("ok") is True, f"not ok: {reply}")
    data = reply["data"]
    actions = data["normalized_actions"]
    check(actions.dtype == np.float32 and actions.shape == (1, 8, 7), f"normalized_actions {actions.dtype} {actions.shape}")
    check(np.array_equal(actions[0], want["normalized_actions"]), f"normalized_actions differ from loopvla run's: max {np.abs(actions[0] - want['normalized_actions']).max()}")
    check(np.array_equal(data["unnormalized_actions"][0], want["unnormalized_actions"]), "unnormalized_actions differ from loopvla run's")
    n = int(want["iterations_run"])
    check(int(data["iterations_run"][0]) == n and int(data["selected_iteration"][0]) == int(want["selected_iteration"]), "iterations_run / selected_iteration")
    check(np.array_equal(data["halting_s"][0][:n], want["halting_s"]) and np.array_equal(data["halting_p"][0][:n], want["halting_p"]), "halting_s / halting_p")
    check(bool(np.all(np.isnan(data["halting_s"][0][n:]))), "halting_s past iterations_run is NaN")
    check(isinstance(data["forward_time"], float) and data["forward_time"] > 0, f"forward_time {data['forward_time']}")
    return actions.tobytes()


def error_message(reply):
    check(reply.get("status") == "error" and reply.get("ok") is False, f"not an error reply: {reply}")
    return reply["error"]["message"]


async def session(server, images, lang, want):
    async with connect(server.uri) as ws:
        metadata = await ws.recv()
        metadata = unpackb(metadata)
        check(metadata["views"] == 2 and metadata["frame"] == {"height": 224, "width": 224}, f"metadata {metadata}")
        message = packb(request(images, lang))
        first = check_against_run(await ask(ws, message), want)
        for _ in range(19):
            check(check_against_run(await ask(ws, message), want) == first, "a repeated request gave other bits")
        print("ok   20 requests: normalized_actions == loopvla run's, identical bits")
        bad = {
            "no examples": ({"do_sample": False}, "examples"),
            "float frames": (request([i.astype(np.float32) for i in images], lang), "uint8"),
            "wrong size": (request([i[:100] for i in images], lang), "224"),
            "one view": (request(images[:1], lang), "2"),
        }
        for what, (msg, needle) in bad.items():
            text = error_message(await ask(ws, msg))
            check(needle in text, f"{what}: the error does not mention {needle!r}: {text!r}")
            print(f"ok   {what} -> error reply: {text}")
        error_message(await ask(ws, b"\xc1 not msgpack"))
        check(check_against_run(await ask(ws, message), want) == first, "after the malformed messages the numbers changed")
        print("ok   the server keeps serving after malformed messages")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", required=True)
    parser.add_argument("--run-output", required=True)
    parser.add_argument("--image", action="append", required=True)
    parser.add_argument("--instruction", required=True)
    args = parser.parse_args()
    want, _ = safetensors_np.read(args.run_output)
    want = {k: (v.astype(np.float32) if v.dtype.kind == "f" else v) for k, v in want.items()}
    images = [png_np.read(p) for p in args.image]
    server = PolicyServer(args.policy)
    try:
        asyncio.run(session(server, images, args.instruction, want))
    finally:
        code = server.stop()
    check(code == 0, f"policy --serve exited {code} on SIGTERM")
    print("check_generated_server: all passed")


if __name__ == "__main__":
    main()
