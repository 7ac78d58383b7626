"""``treeskel keys``: create, revoke and list the service's API keys (added through an entry point).

Examples
--------
::

    $ treeskel keys create tablet-3
    tsk_...   (shown once; store it on the device)
    $ treeskel keys list
    $ treeskel keys revoke tablet-3
"""

from __future__ import annotations

import argparse
import sys
import time

import redis

from service import keys
from service.settings import get_settings
from treeskel.errors import TreeskelError


def register(subparsers) -> None:
    parser = subparsers.add_parser("keys", help="manage the service's API keys (Redis from TREESKEL_REDIS_URL)")
    sub = parser.add_subparsers(title="actions", metavar="ACTION", required=True)
    create = sub.add_parser("create", help="create a key and print it (once)")
    create.add_argument("name", help="the device or front end it is for, e.g. tablet-3")
    create.add_argument("--max-jobs", type=int, default=None, help="jobs in flight for this key (default: the service's limit)")
    create.set_defaults(func=_create)
    revoke = sub.add_parser("revoke", help="revoke a key; requests with it get 401 from then on")
    revoke.add_argument("name")
    revoke.set_defaults(func=_revoke)
    sub.add_parser("list", help="list key names (never the keys)").set_defaults(func=_list)


def _redis() -> tuple[redis.Redis, object]:
    settings = get_settings()
    r = redis.Redis.from_url(settings.redis_url, decode_responses=True)
    try:
        r.ping()
    except redis.RedisError as err:
        raise TreeskelError(f"cannot reach Redis at {settings.redis_url}: {err}") from None
    return r, settings


def _create(args: argparse.Namespace) -> int:
    r, settings = _redis()
    try:
        token = keys.create(r, settings, args.name, max_jobs_in_flight=args.max_jobs)
    except ValueError as err:
        raise TreeskelError(str(err)) from None
    print(token)
    return 0


def _revoke(args: argparse.Namespace) -> int:
    r, settings = _redis()
    if not keys.revoke(r, settings, args.name):
        raise TreeskelError(f"no key named {args.name!r}")
    print(f"revoked {args.name}", file=sys.stderr)
    return 0


def _list(args: argparse.Namespace) -> int:
    r, settings = _redis()
    for key in keys.list_keys(r, settings):
        created = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(key.created_at))
        limit = f"  max_jobs={key.max_jobs_in_flight}" if key.max_jobs_in_flight else ""
        print(f"{key.name}  created {created}{limit}")
    return 0
