#!/usr/bin/env bash
# The tests' own PostgreSQL server (Debian's postgresql-15): `start DIR` makes a cluster in DIR/data
# (initdb, trust authentication for the local user "hilbench"), serves it on a Unix socket in DIR
# and on no TCP port, and creates the database "hilbench"; `stop DIR` stops it. PostgreSQL refuses
# to run as root: as root the server runs as the "postgres" user the package made.
# The database is then postgresql:///hilbench?host=DIR&user=hilbench; `db DIR NAME` makes another
# (each test that counts rows its own).
set -euo pipefail
cmd=${1:?start|stop|restart DIR, or db DIR NAME} dir=${2:?DIR}
bin=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -1)
[ -x "$bin/pg_ctl" ] || { echo "pg_server.sh: no PostgreSQL server (Debian package postgresql)" >&2; exit 1; }
as_server() {
  if [ "$(id -u)" = 0 ]; then runuser -u postgres -- "$@"; else "$@"; fi
}
pg_ctl_() { as_server "$bin/pg_ctl" -D "$dir/data" "$@"; }
running() { [ -f "$dir/data/postmaster.pid" ] && pg_ctl_ status >/dev/null 2>&1; }

case $cmd in
  start)
    if [ -d "$dir/data" ] && running; then pg_ctl_ -m immediate stop >/dev/null 2>&1 || true; fi
    rm -rf "$dir"
    mkdir -p "$dir"
    [ "$(id -u)" = 0 ] && chown postgres: "$dir"
    as_server "$bin/initdb" -D "$dir/data" -U hilbench --auth=trust -E UTF8 --locale=C.UTF-8 \
      >"$dir/initdb.log" 2>&1 || { cat "$dir/initdb.log" >&2; exit 1; }
    pg_ctl_ -w -t 60 -l "$dir/server.log" \
      -o "-c listen_addresses='' -c unix_socket_directories='$dir' -c max_connections=60" start \
      >/dev/null || { cat "$dir/server.log" >&2; exit 1; }
    as_server "$bin/createdb" -h "$dir" -U hilbench hilbench
    echo "postgresql:///hilbench?host=$dir&user=hilbench"
    ;;
  stop)
    if [ -d "$dir/data" ] && running; then pg_ctl_ -w -m fast stop >/dev/null; fi
    ;;
  restart)  # the same cluster again (after a stop)
    pg_ctl_ -w -t 60 -l "$dir/server.log" \
      -o "-c listen_addresses='' -c unix_socket_directories='$dir' -c max_connections=60" start \
      >/dev/null || { cat "$dir/server.log" >&2; exit 1; }
    ;;
  db)  # db DIR NAME: a fresh database NAME on the running server (each test its own)
    name=${3:?db DIR NAME}
    "$bin/dropdb" -h "$dir" -U hilbench --if-exists "$name"
    "$bin/createdb" -h "$dir" -U hilbench "$name"
    echo "postgresql:///$name?host=$dir&user=hilbench"
    ;;
  *) echo "pg_server.sh: start|stop|restart DIR | db DIR NAME" >&2; exit 2 ;;
esac
