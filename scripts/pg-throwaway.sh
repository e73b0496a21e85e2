#!/usr/bin/env bash
# A throwaway PostgreSQL cluster for the test suite, on a Unix socket only (no TCP port).
#
#   source scripts/pg-throwaway.sh start   # starts it and exports AOGPLAN_TEST_POSTGRES_URL
#   scripts/pg-throwaway.sh stop           # stops it and deletes its files
#
# Settings (environment): PG_THROWAWAY_DIR (default /tmp/aogplan-pg), PG_THROWAWAY_PORT
# (default 55432; only names the socket file). As root, the cluster runs as user postgres
# (PostgreSQL refuses to run as root). Durability is switched off: it is test data.

_pg_dir="${PG_THROWAWAY_DIR:-/tmp/aogplan-pg}"
_pg_port="${PG_THROWAWAY_PORT:-55432}"
_pg_bin="$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1)"

_pg_as() {
  if [ "$(id -u)" = 0 ]; then runuser -u postgres -- "$@"; else "$@"; fi
}

_pg_start() {
  if [ -z "$_pg_bin" ] || [ ! -x "$_pg_bin/initdb" ]; then
    echo "pg-throwaway: PostgreSQL is not installed (apt-get install postgresql)" >&2
    return 1
  fi
  mkdir -p "$_pg_dir"
  [ "$(id -u)" = 0 ] && chown postgres "$_pg_dir"
  if [ ! -f "$_pg_dir/data/PG_VERSION" ]; then
    _pg_as "$_pg_bin/initdb" -D "$_pg_dir/data" -U postgres -A trust --no-sync >/dev/null || return 1
  fi
  if ! _pg_as "$_pg_bin/pg_ctl" -D "$_pg_dir/data" status >/dev/null 2>&1; then
    _pg_as "$_pg_bin/pg_ctl" -D "$_pg_dir/data" -l "$_pg_dir/log" -w -o \
      "-k $_pg_dir -p $_pg_port -c listen_addresses='' -c fsync=off -c synchronous_commit=off -c full_page_writes=off -c max_connections=200" \
      start >/dev/null || { cat "$_pg_dir/log" >&2; return 1; }
  fi
  export AOGPLAN_TEST_POSTGRES_URL="postgresql+psycopg://postgres@/postgres?host=$_pg_dir&port=$_pg_port"
  echo "pg-throwaway: running; AOGPLAN_TEST_POSTGRES_URL=$AOGPLAN_TEST_POSTGRES_URL" >&2
}

_pg_stop() {
  if [ -n "$_pg_bin" ] && [ -f "$_pg_dir/data/PG_VERSION" ]; then
    _pg_as "$_pg_bin/pg_ctl" -D "$_pg_dir/data" -m immediate stop >/dev/null 2>&1 || true
  fi
  rm -rf "$_pg_dir"
}

case "${1:-}" in
  start) _pg_start ;;
  stop) _pg_stop ;;
  *) echo "usage: source scripts/pg-throwaway.sh start | scripts/pg-throwaway.sh stop" >&2; false ;;
esac
