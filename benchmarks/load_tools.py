"""The load tools of bench_serving.py: wrk (Debian's `wrk`, driven by plan_load.lua) or, where
it is not installed, a bounded async httpx client. Each run returns requests, errors,
requests/s and latency percentiles in the same shape."""

from __future__ import annotations

import asyncio
import json
import subprocess
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
MAX_REQUESTS = 500_000  # per run, httpx client only (wrk is bounded by time)


def run_wrk(
    url: str, method: str, path: str, key: str, bodies: Path, clients: int, seconds: float
) -> dict:
    command = [
        "wrk",
        "-t1",  # one client thread: on a 2-core machine every other core serves
        f"-c{clients}",
        f"-d{max(1, round(seconds))}s",
        "--timeout",
        "30s",
        "-s",
        str(HERE / "plan_load.lua"),
        url,
        "--",
        path,
        key or "-",
        str(bodies),
        method,
    ]
    done = subprocess.run(command, capture_output=True, text=True, timeout=seconds + 60)
    line = next((x for x in done.stdout.splitlines() if x.startswith("WRK_JSON ")), None)
    if done.returncode != 0 or line is None:
        raise SystemExit(f"wrk failed ({done.returncode}): {done.stdout[-2000:]}{done.stderr}")
    raw = json.loads(line.removeprefix("WRK_JSON "))
    errors = sum(raw[k] for k in ("connect", "read", "write", "status", "timeout"))
    seconds_run = raw["duration_us"] / 1e6
    return {
        "requests": raw["requests"],
        "errors": errors,
        "rps": raw["requests"] / seconds_run,
        "p50_ms": raw["p50_us"] / 1000,
        "p90_ms": raw["p90_us"] / 1000,
        "p99_ms": raw["p99_us"] / 1000,
        "max_ms": raw["max_us"] / 1000,
    }


def run_httpx(
    url: str, method: str, path: str, key: str, bodies: list[dict], clients: int, seconds: float
) -> dict:
    import httpx
    import numpy as np

    latencies: list[float] = []
    errors = 0
    encoded = [json.dumps(b).encode() for b in bodies]
    headers = {"Content-Type": "application/json"}
    if key:
        headers["Authorization"] = f"Bearer {key}"

    async def client(http: httpx.AsyncClient, offset: int, until: float) -> None:
        nonlocal errors
        i = offset
        while time.perf_counter() < until and len(latencies) < MAX_REQUESTS:
            i = (i + 1) % len(encoded)
            started = time.perf_counter()
            try:
                if method == "GET":
                    response = await http.get(path)
                else:
                    response = await http.post(path, content=encoded[i], headers=headers)
                ok = response.status_code == 200
            except httpx.HTTPError:
                ok = False
            latencies.append(time.perf_counter() - started)
            errors += not ok

    async def main() -> float:
        limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)
        async with httpx.AsyncClient(base_url=url, limits=limits, timeout=30) as http:
            started = time.perf_counter()
            until = started + seconds
            await asyncio.gather(*(client(http, k * 17, until) for k in range(clients)))
            return time.perf_counter() - started

    elapsed = asyncio.run(main())
    ms = np.asarray(latencies) * 1000
    return {
        "requests": len(latencies),
        "errors": errors,
        "rps": len(latencies) / elapsed,
        "p50_ms": float(np.percentile(ms, 50)),
        "p90_ms": float(np.percentile(ms, 90)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
    }
