-- wrk script of benchmarks/bench_serving.py: POSTs JSON bodies read from a file, one per line,
-- in turn, and prints a one-line JSON summary that the script parses.
--   wrk -t1 -c8 -d5s --latency -s plan_load.lua http://127.0.0.1:PORT -- /plan KEY bodies.jsonl POST
-- KEY "-" sends no Authorization header; method GET sends no body (GET /healthz).
local requests = {}
local next_index = 0

function init(args)
  local path, key, file, method = args[1], args[2], args[3], args[4] or "POST"
  local headers = { ["Content-Type"] = "application/json" }
  if key ~= nil and key ~= "" and key ~= "-" then
    headers["Authorization"] = "Bearer " .. key
  end
  -- Formatted once: building a request per call would load the client, not the server.
  for line in io.lines(file) do
    if method == "GET" then
      requests[#requests + 1] = wrk.format("GET", path, {})
    else
      requests[#requests + 1] = wrk.format(method, path, headers, line)
    end
  end
  next_index = math.random(#requests) - 1
end

function request()
  next_index = next_index % #requests + 1
  return requests[next_index]
end

function done(summary, latency, requests_)
  local e = summary.errors
  io.write(string.format(
    'WRK_JSON {"requests": %d, "duration_us": %d, "connect": %d, "read": %d, "write": %d, ' ..
    '"status": %d, "timeout": %d, "p50_us": %d, "p90_us": %d, "p99_us": %d, "max_us": %d}\n',
    summary.requests, summary.duration, e.connect, e.read, e.write, e.status, e.timeout,
    latency:percentile(50), latency:percentile(90), latency:percentile(99), latency.max))
end
