#!/usr/bin/env bash
# Throwaway backends for the scale-out tests: a PostgreSQL 15 cluster and an S3-compatible
# store (moto's server), both on free loopback ports, both living under one directory.
#
#   eval "$(scripts/test-backends.sh start DIR)"   # starts both, prints `export` lines
#     (in a `set -e` script assign first, `env="$(… start DIR)"; eval "$env"`: a failed
#     start inside `eval "$(…)"` is not seen)
#   scripts/test-backends.sh env DIR               # prints the same lines again
#   scripts/test-backends.sh stop DIR              # stops both; safe to call twice
#
# `start` exports SPINRATE_TEST_DATABASE_URL (database `spinrate`, superuser `postgres`, trust
# auth), SPINRATE_TEST_S3_ENDPOINT, SPINRATE_TEST_S3_BUCKET (`spinrate-test`, created),
# SPINRATE_TEST_PYTHON (a python with boto3, for listing the bucket), and the AWS_* variables
# moto accepts. Only those lines go to stdout; progress goes to stderr and the servers' logs
# to DIR/postgres.log and DIR/moto.log. A `start` on a DIR already in use stops what runs
# there and starts afresh. Needs Debian 12's `postgresql` package and moto in .venv-tools
# (both installed by scripts/setup.sh). As root, the cluster runs as the `postgres` user.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
PG_BIN="${SPINRATE_PG_BIN:-/usr/lib/postgresql/15/bin}"
BUCKET="spinrate-test"
DATABASE="spinrate"

say() { echo "test-backends: $*" >&2; }
die() {
  say "$*"
  exit 1
}

usage() {
  echo "usage: $0 start DIR | env DIR | stop DIR" >&2
  exit 2
}

# Runs a command as the cluster's owner: `postgres` when we are root (initdb refuses root).
as_pg() {
  if [ "$(id -u)" = 0 ]; then
    runuser -u postgres -- "$@"
  else
    "$@"
  fi
}

# A python with boto3: the tools venv's, else one on PATH that has it (may be empty).
tools_python() {
  local candidate
  for candidate in "$ROOT/.venv-tools/bin/python" python3; do
    if command -v "$candidate" >/dev/null 2>&1 && "$candidate" -c 'import boto3' 2>/dev/null; then
      command -v "$candidate"
      return
    fi
  done
}

moto_bin() {
  if [ -x "$ROOT/.venv-tools/bin/moto_server" ]; then
    echo "$ROOT/.venv-tools/bin/moto_server"
  elif command -v moto_server >/dev/null 2>&1; then
    command -v moto_server
  else
    die "moto_server not found (run scripts/setup.sh: it installs moto into .venv-tools)"
  fi
}

# A free TCP port on 127.0.0.1 (the kernel's choice for port 0; released before use, so a
# race with another process is possible but unlikely).
free_port() {
  local python
  for python in "$ROOT/.venv-tools/bin/python" python3; do
    if command -v "$python" >/dev/null 2>&1; then
      "$python" -c 'import socket
s = socket.socket()
s.bind(("127.0.0.1", 0))
print(s.getsockname()[1])
s.close()'
      return
    fi
  done
  # No python at all: try ports until one refuses a connection.
  local port
  for _ in $(seq 1 200); do
    port=$((20000 + RANDOM % 40000))
    if ! (exec 3<>"/dev/tcp/127.0.0.1/$port") 2>/dev/null; then
      echo "$port"
      return
    fi
  done
  die "no free port found"
}

stop_backends() {
  local dir="$1"
  if [ -f "$dir/pg/postmaster.pid" ]; then
    say "stopping PostgreSQL in $dir/pg"
    as_pg "$PG_BIN/pg_ctl" stop -D "$dir/pg" -m fast -w -t 60 >>"$dir/postgres.log" 2>&1 \
      || say "pg_ctl stop failed (already stopped?); see $dir/postgres.log"
  fi
  if [ -f "$dir/moto.pid" ]; then
    local pid
    pid="$(cat "$dir/moto.pid")"
    # Only our moto: a stale pid file must not make us kill an unrelated process.
    if [ -n "$pid" ] && grep -q moto "/proc/$pid/cmdline" 2>/dev/null; then
      say "stopping moto (pid $pid)"
      kill "$pid" 2>/dev/null || true
      for _ in $(seq 1 50); do
        kill -0 "$pid" 2>/dev/null || break
        sleep 0.1
      done
      kill -9 "$pid" 2>/dev/null || true
    fi
    rm -f "$dir/moto.pid"
  fi
  rm -f "$dir/env"
}

start_postgres() {
  local dir="$1" port="$2"
  [ -x "$PG_BIN/initdb" ] || die "$PG_BIN/initdb not found (apt-get install postgresql)"
  rm -rf "$dir/pg" "$dir/pg-socket"
  mkdir -p "$dir/pg" "$dir/pg-socket"
  : >"$dir/postgres.log"
  if [ "$(id -u)" = 0 ]; then
    getent passwd postgres >/dev/null || die "no 'postgres' user (it comes with the postgresql package)"
    chown postgres: "$dir/pg" "$dir/pg-socket" "$dir/postgres.log"
    chmod 0755 "$dir"
    # The cluster's owner must be able to reach DIR: every parent must be traversable.
    runuser -u postgres -- test -x "$dir/pg" \
      || die "user postgres cannot reach $dir (a parent directory is not traversable); pick a DIR under /tmp or /work"
  fi
  chmod 0700 "$dir/pg"
  say "initdb $dir/pg"
  as_pg "$PG_BIN/initdb" -D "$dir/pg" -U postgres --auth=trust --encoding=UTF8 --locale=C.UTF-8 \
    --no-sync --no-instructions >>"$dir/postgres.log" 2>&1 \
    || die "initdb failed; see $dir/postgres.log"
  # A throwaway cluster: no durability needed, and several test processes connect at once.
  as_pg "$PG_BIN/pg_ctl" start -D "$dir/pg" -l "$dir/postgres.log" -w -t 60 \
    -o "-p $port -k $dir/pg-socket -c listen_addresses=127.0.0.1 -c max_connections=300 -c fsync=off -c synchronous_commit=off -c full_page_writes=off" \
    >&2 || die "PostgreSQL did not start; see $dir/postgres.log"
  psql "postgresql://postgres@127.0.0.1:$port/postgres" -v ON_ERROR_STOP=1 -qAt \
    -c "CREATE DATABASE $DATABASE" >&2 || die "could not create database $DATABASE"
}

start_moto() {
  local dir="$1" port="$2" bin
  bin="$(moto_bin)"
  : >"$dir/moto.log"
  # Detached, and not on our stdout: `eval "$(… start DIR)"` waits for stdout to close.
  # moto ≥ 5 serves every mocked service on one port; only S3 is used.
  setsid "$bin" -H 127.0.0.1 -p "$port" </dev/null >>"$dir/moto.log" 2>&1 &
  echo $! >"$dir/moto.pid"
  local endpoint="http://127.0.0.1:$port"
  for _ in $(seq 1 150); do
    if curl -s -o /dev/null "$endpoint/moto-api/"; then
      break
    fi
    kill -0 "$(cat "$dir/moto.pid")" 2>/dev/null || die "moto exited; see $dir/moto.log"
    sleep 0.2
  done
  curl -s -o /dev/null "$endpoint/moto-api/" || die "moto did not answer on $endpoint; see $dir/moto.log"
  # moto does not check signatures: a plain PUT creates the bucket (us-east-1 needs no body).
  curl -fsS -o /dev/null -X PUT "$endpoint/$BUCKET" || die "could not create bucket $BUCKET"
  curl -fsS -o /dev/null -I "$endpoint/$BUCKET" || die "bucket $BUCKET not there after creation"
}

start_backends() {
  local dir="$1"
  mkdir -p "$dir"
  dir="$(cd "$dir" && pwd)"
  stop_backends "$dir"
  # Half-started backends are stopped again when anything below fails.
  trap "stop_backends '$dir'" EXIT
  local pg_port moto_port
  pg_port="$(free_port)"
  start_postgres "$dir" "$pg_port"
  moto_port="$(free_port)"
  start_moto "$dir" "$moto_port"
  local python
  python="$(tools_python)"
  [ -n "$python" ] || say "no python with boto3 found; SPINRATE_TEST_PYTHON left empty"
  {
    printf 'export SPINRATE_TEST_DATABASE_URL=%q\n' "postgres://postgres@127.0.0.1:$pg_port/$DATABASE"
    printf 'export SPINRATE_TEST_S3_ENDPOINT=%q\n' "http://127.0.0.1:$moto_port"
    printf 'export SPINRATE_TEST_S3_BUCKET=%q\n' "$BUCKET"
    printf 'export SPINRATE_TEST_PYTHON=%q\n' "$python"
    printf 'export AWS_ACCESS_KEY_ID=test\n'
    printf 'export AWS_SECRET_ACCESS_KEY=test\n'
    printf 'export AWS_REGION=us-east-1\n'
  } >"$dir/env"
  trap - EXIT
  say "PostgreSQL on 127.0.0.1:$pg_port, S3 (moto) on 127.0.0.1:$moto_port; logs in $dir"
  cat "$dir/env"
}

[ $# -eq 2 ] || usage
case "$1" in
  start) start_backends "$2" ;;
  stop)
    [ -d "$2" ] || exit 0
    stop_backends "$(cd "$2" && pwd)"
    ;;
  env)
    [ -f "$2/env" ] || die "no backends running in $2"
    cat "$2/env"
    ;;
  *) usage ;;
esac
