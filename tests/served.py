"""A running ``evoplat dashboard`` for the tests, and the job they serve."""

from __future__ import annotations

import json
import re
import subprocess
import urllib.error
import urllib.request

from sample_jobs import P_MORPHOLOGY, arrowbot_job

JOB = arrowbot_job("dash", seed=5, replicates=2, generations=6, population=10, sweep=P_MORPHOLOGY)


class Served:
    """A running ``evoplat dashboard`` and the address it printed."""

    def __init__(self, process: subprocess.Popen[str], link: str):
        self.process, self.link = process, link
        self.base = link.split("?")[0].rstrip("/")

    def get(self, path: str, token: str | None = None) -> tuple[int, str]:
        request = urllib.request.Request(self.base + path)
        if token:
            request.add_header("Authorization", f"Bearer {token}")
        try:
            with urllib.request.urlopen(request, timeout=30) as response:
                return response.status, response.read().decode()
        except urllib.error.HTTPError as exc:
            return exc.code, exc.read().decode()

    def json(self, path: str) -> object:
        status, body = self.get(path)
        assert status == 200, body
        return json.loads(body)


def serve(evoplat_bin: str, *args: str) -> Served:
    """Start the command and wait for the line that says where it listens."""
    process = subprocess.Popen(
        [evoplat_bin, "dashboard", "--port", "0", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert process.stdout is not None
    line = process.stdout.readline()
    found = re.search(r"at '?(http://[^'\s]+)'?", line)
    if found is None:
        process.kill()
        raise AssertionError(
            f"no address printed: {line!r} {process.stderr.read() if process.stderr else ''}"
        )
    return Served(process, found.group(1))


def stop(served: Served) -> None:
    served.process.terminate()
    try:
        served.process.wait(timeout=30)
    except subprocess.TimeoutExpired:
        served.process.kill()
        served.process.wait()
