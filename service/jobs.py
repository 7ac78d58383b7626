"""Job records in Redis: our own state machine, shared by the API (creates, reads, cancels) and the workers.

States: ``queued`` -> ``running`` (stage, progress 0-1) -> ``succeeded`` | ``failed`` (problem);
``queued``/``running`` -> ``cancelled``. Every transition is a compare-and-set in a Lua script, so
two deliveries of one message can never both finish a job: finishing needs the attempt token that
the running delivery wrote when it took the job.

Keys (under the settings' prefix): ``job:<id>`` (hash), ``job:<id>:attempts`` (list of JSON),
``jobs:<owner>`` (sorted by creation), ``inflight:<owner>`` (set), ``reuse:<owner>:<sha>:<params>``,
``idem:<owner>:<key>``, ``lease:<id>``, ``running`` (set), ``stats:*``.
"""

from __future__ import annotations

import hashlib
import json
import time
import uuid
from typing import Any

import redis

from service.settings import Settings

STATES = ("queued", "running", "succeeded", "failed", "cancelled")
TERMINAL = ("succeeded", "failed", "cancelled")
DURATION_BUCKETS = (1, 2, 5, 10, 20, 30, 60, 120, 300, 600, 1800, 3600)

_CREATE = """
-- KEYS: job, jobs-index, inflight, reuse, idem, stats ; ARGV: id, now, limit, idem_ttl, fingerprint, n_fields, fields...
local jp = string.sub(KEYS[1], 1, #KEYS[1] - #ARGV[1])
if KEYS[5] ~= '' then
  local prior = redis.call('HGETALL', KEYS[5])
  if #prior > 0 then
    local rec = {}
    for i = 1, #prior, 2 do rec[prior[i]] = prior[i + 1] end
    if redis.call('EXISTS', jp .. rec['job']) == 1 then
      if rec['fingerprint'] ~= ARGV[5] then return {'conflict', rec['job']} end
      return {'idempotent', rec['job']}
    end
  end
end
local reuse = redis.call('GET', KEYS[4])
if reuse then
  local st = redis.call('HGET', jp .. reuse, 'state')
  if st == 'queued' or st == 'running' or st == 'succeeded' then
    if KEYS[5] ~= '' then
      redis.call('HSET', KEYS[5], 'job', reuse, 'fingerprint', ARGV[5])
      redis.call('EXPIRE', KEYS[5], tonumber(ARGV[4]))
    end
    return {'reused', reuse}
  end
end
if redis.call('SCARD', KEYS[3]) >= tonumber(ARGV[3]) then return {'busy', ''} end
local n = tonumber(ARGV[6])
local fields = {}
for i = 1, 2 * n do fields[i] = ARGV[6 + i] end
redis.call('HSET', KEYS[1], unpack(fields))
redis.call('ZADD', KEYS[2], ARGV[2], ARGV[1])
redis.call('SADD', KEYS[3], ARGV[1])
redis.call('SET', KEYS[4], ARGV[1])
if KEYS[5] ~= '' then
  redis.call('HSET', KEYS[5], 'job', ARGV[1], 'fingerprint', ARGV[5])
  redis.call('EXPIRE', KEYS[5], tonumber(ARGV[4]))
end
redis.call('HINCRBY', KEYS[6], 'queued', 1)
return {'created', ARGV[1]}
"""

_TRANSITION = """
-- KEYS: job, stats, inflight, running ; ARGV: allowed states (space separated), token ('' = any), new state ('' = keep), fields...
local st = redis.call('HGET', KEYS[1], 'state')
if not st then return 0 end
if not string.find(' ' .. ARGV[1] .. ' ', ' ' .. st .. ' ', 1, true) then return 0 end
if ARGV[2] ~= '' and redis.call('HGET', KEYS[1], 'attempt_token') ~= ARGV[2] then return 0 end
if #ARGV > 3 then redis.call('HSET', KEYS[1], unpack(ARGV, 4)) end
if ARGV[3] ~= '' and ARGV[3] ~= st then
  redis.call('HSET', KEYS[1], 'state', ARGV[3])
  redis.call('HINCRBY', KEYS[2], st, -1)
  redis.call('HINCRBY', KEYS[2], ARGV[3], 1)
  local id = redis.call('HGET', KEYS[1], 'id')
  if ARGV[3] == 'running' then redis.call('SADD', KEYS[4], id) else redis.call('SREM', KEYS[4], id) end
  if ARGV[3] == 'succeeded' or ARGV[3] == 'failed' or ARGV[3] == 'cancelled' then
    redis.call('SREM', KEYS[3], id)
  end
end
return 1
"""


class Jobs:
    """Operations on job records; one instance per process (it caches the Lua scripts)."""

    def __init__(self, r: redis.Redis, s: Settings) -> None:
        self.r, self.s = r, s
        self._create = r.register_script(_CREATE)
        self._transition = r.register_script(_TRANSITION)

    # -- keys
    def job_key(self, job_id: str) -> str:
        return self.s.key("job", job_id)

    def _stats(self) -> str:
        return self.s.key("stats", "jobs_by_state")

    # -- creation and reading
    def create(self, owner: str, cloud: dict[str, Any], params: dict[str, Any], *, limit: int,
               idempotency_key: str | None = None) -> tuple[str, str]:
        """Create a queued job, or return an existing one. Returns ``(outcome, job_id)``.

        ``outcome`` is ``created``, ``idempotent`` (same Idempotency-Key), ``reused`` (same cloud bytes
        and parameters, not failed), ``conflict`` (Idempotency-Key reused with another request) or
        ``busy`` (too many jobs in flight).
        """
        params_json = json.dumps(params, sort_keys=True, separators=(",", ":"))
        params_hash = hashlib.sha256(params_json.encode()).hexdigest()[:32]
        fingerprint = f"{cloud['id']}:{params_hash}"
        job_id = uuid.uuid4().hex
        now = time.time()
        fields = {"id": job_id, "owner": owner, "cloud_id": cloud["id"], "cloud_sha256": cloud["sha256"],
                  "cloud_format": cloud["format"], "cloud_key": cloud["storage_key"], "n_points": str(cloud["n_points"]), "params": params_json,
                  "params_hash": params_hash, "state": "queued", "stage": "", "progress": "0",
                  "created_at": repr(now), "deliveries": "0"}
        flat = [x for kv in fields.items() for x in kv]
        keys = [self.job_key(job_id), self.s.key("jobs", owner), self.s.key("inflight", owner),
                self.s.key("reuse", owner, cloud["sha256"], params_hash),
                self.s.key("idem", owner, hashlib.sha256(idempotency_key.encode()).hexdigest()) if idempotency_key else "",
                self._stats()]
        outcome, found = self._create(keys=keys, args=[job_id, now, limit, self.s.idempotency_ttl_seconds,
                                                       fingerprint, len(fields), *flat])
        return outcome, found

    def get(self, job_id: str) -> dict[str, str] | None:
        rec = self.r.hgetall(self.job_key(job_id))
        return rec or None

    def get_owned(self, job_id: str, owner: str) -> dict[str, str] | None:
        rec = self.get(job_id)
        return rec if rec and rec.get("owner") == owner else None

    def list(self, owner: str, *, offset: int, limit: int) -> tuple[list[dict[str, str]], int]:
        index = self.s.key("jobs", owner)
        ids = self.r.zrevrange(index, offset, offset + limit - 1)
        pipe = self.r.pipeline()
        for job_id in ids:
            pipe.hgetall(self.job_key(job_id))
        return [rec for rec in pipe.execute() if rec], self.r.zcard(index)

    def attempts(self, job_id: str) -> list[dict[str, Any]]:
        return [json.loads(a) for a in self.r.lrange(self.job_key(job_id) + ":attempts", 0, -1)]

    # -- transitions
    def transition(self, rec_or_id: dict[str, str] | str, allowed: tuple[str, ...], new_state: str = "",
                   token: str = "", **fields: Any) -> bool:
        rec = rec_or_id if isinstance(rec_or_id, dict) else self.get(rec_or_id)
        if rec is None:
            return False
        flat = []
        for k, v in fields.items():
            flat += [k, v if isinstance(v, str) else json.dumps(v) if isinstance(v, (dict, list)) else repr(v) if isinstance(v, float) else str(v)]
        keys = [self.job_key(rec["id"]), self._stats(), self.s.key("inflight", rec["owner"]), self.s.key("running")]
        return bool(self._transition(keys=keys, args=[" ".join(allowed), token, new_state, *flat]))

    def cancel(self, rec: dict[str, str]) -> bool:
        return self.transition(rec, ("queued", "running"), "cancelled", finished_at=time.time(), stage="")

    def delete(self, rec: dict[str, str]) -> None:
        """Remove a job's record and indices (its result files are the caller's to delete)."""
        owner, job_id = rec["owner"], rec["id"]
        reuse = self.s.key("reuse", owner, rec["cloud_sha256"], rec["params_hash"])
        pipe = self.r.pipeline()
        pipe.delete(self.job_key(job_id), self.job_key(job_id) + ":attempts", self.s.key("lease", job_id))
        pipe.zrem(self.s.key("jobs", owner), job_id)
        pipe.srem(self.s.key("inflight", owner), job_id)
        pipe.srem(self.s.key("running"), job_id)
        pipe.hincrby(self._stats(), rec["state"], -1)
        pipe.execute()
        # Only forget the reuse entry if it still points at this job (a newer job may own it).
        if self.r.get(reuse) == job_id:
            self.r.delete(reuse)

    def inflight(self, owner: str) -> int:
        return self.r.scard(self.s.key("inflight", owner))

    # -- worker side
    def take_lease(self, job_id: str, token: str) -> bool:
        return bool(self.r.set(self.s.key("lease", job_id), token, nx=True, ex=self.s.lease_seconds))

    def renew_lease(self, job_id: str, token: str) -> bool:
        key = self.s.key("lease", job_id)
        if self.r.get(key) != token:
            return False
        return bool(self.r.expire(key, self.s.lease_seconds))

    def release_lease(self, job_id: str, token: str) -> None:
        key = self.s.key("lease", job_id)
        if self.r.get(key) == token:
            self.r.delete(key)

    def orphaned(self) -> list[str]:
        """Running jobs whose lease lapsed: their worker died. Each is returned to one caller only for a while."""
        found = []
        for job_id in self.r.smembers(self.s.key("running")):
            if self.r.exists(self.s.key("lease", job_id)):
                continue
            if self.r.hget(self.job_key(job_id), "state") != "running":
                self.r.srem(self.s.key("running"), job_id)
                continue
            if self.r.set(self.s.key("requeued", job_id), "1", nx=True, ex=max(2 * self.s.lease_seconds, 10)):
                found.append(job_id)
        return found

    def count_delivery(self, job_id: str, attempt: dict[str, Any]) -> int:
        pipe = self.r.pipeline()
        pipe.hincrby(self.job_key(job_id), "deliveries", 1)
        pipe.rpush(self.job_key(job_id) + ":attempts", json.dumps(attempt))
        return int(pipe.execute()[0])

    def end_attempt(self, job_id: str, token: str, outcome: str) -> None:
        """Record how the attempt with ``token`` ended (for operators and the exactly-once tests)."""
        key = self.job_key(job_id) + ":attempts"
        for i, raw in enumerate(self.r.lrange(key, 0, -1)):
            entry = json.loads(raw)
            if entry.get("token") == token:
                entry.update(outcome=outcome, ended_at=time.time())
                self.r.lset(key, i, json.dumps(entry))
                return

    def record_success_stats(self, seconds: float, n_points: int) -> None:
        pipe = self.r.pipeline()
        key = self.s.key("stats", "duration")
        for b in DURATION_BUCKETS:
            if seconds <= b:
                pipe.hincrby(key, f"le:{b}", 1)
        pipe.hincrbyfloat(key, "sum", seconds)
        pipe.hincrby(key, "count", 1)
        pipe.incrby(self.s.key("stats", "points"), n_points)
        pipe.execute()

    def stats(self) -> dict[str, Any]:
        by_state = {k: max(0, int(v)) for k, v in self.r.hgetall(self._stats()).items()}
        duration = self.r.hgetall(self.s.key("stats", "duration"))
        return {"by_state": {s: by_state.get(s, 0) for s in STATES}, "duration": duration,
                "points": int(self.r.get(self.s.key("stats", "points")) or 0)}
