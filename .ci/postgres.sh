#!/usr/bin/env bash
# CI helper: a local PostgreSQL server for the optuna storage test.
#
# Installs Debian's postgresql (if absent) and the psycopg2 driver, starts a
# cluster, creates a user and a database, and prints ONE line on stdout: the
# database URL. Everything else goes to stderr. On any failure it prints no URL
# and exits non-zero, so that
#
#     TUNER_TEST_POSTGRES_URL="$(.ci/postgres.sh || true)"
#
# leaves the variable empty and the PostgreSQL test skips instead of failing.
set -uo pipefail

USER_NAME="${TUNER_PG_USER:-tuner}"
PASSWORD="${TUNER_PG_PASSWORD:-tuner}"
DB_NAME="${TUNER_PG_DB:-tuner_test}"

log() { echo "postgres.sh: $*" >&2; }
fail() { log "$*; no PostgreSQL for the tests"; exit 1; }

if [ "$(id -u)" -eq 0 ]; then
    SUDO=()
elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
    SUDO=(sudo -n)
else
    fail "needs root (or password-less sudo) to install and start the server"
fi

# 1. the server (Debian's package brings pg_ctlcluster and a 'main' cluster)
if ! command -v pg_lsclusters >/dev/null 2>&1; then
    log "installing postgresql with apt-get"
    export DEBIAN_FRONTEND=noninteractive
    "${SUDO[@]}" apt-get update -qq >&2 || fail "apt-get update failed"
    "${SUDO[@]}" apt-get install -y -qq postgresql >&2 || fail "apt-get install postgresql failed"
fi

# 2. the driver, from PyPI; the project's 'postgres' extra names the same package
python -m pip install -q "psycopg2-binary>=2.9" >&2 || fail "pip install psycopg2-binary failed"

# 3. a running cluster: the first one listed, created if there is none
read -r VERSION CLUSTER PORT STATUS _ < <(pg_lsclusters -h 2>/dev/null | head -n 1)
if [ -z "${VERSION:-}" ]; then
    VERSION="$(ls /usr/lib/postgresql 2>/dev/null | sort -V | tail -n 1)"
    [ -n "$VERSION" ] || fail "no PostgreSQL version under /usr/lib/postgresql"
    "${SUDO[@]}" pg_createcluster "$VERSION" main >&2 || fail "pg_createcluster failed"
    read -r VERSION CLUSTER PORT STATUS _ < <(pg_lsclusters -h | head -n 1)
fi
if [ "$STATUS" != "online" ]; then
    log "starting cluster $VERSION/$CLUSTER on port $PORT"
    "${SUDO[@]}" pg_ctlcluster "$VERSION" "$CLUSTER" start >&2 \
        || "${SUDO[@]}" service postgresql start >&2 \
        || fail "could not start cluster $VERSION/$CLUSTER"
fi
for _ in $(seq 1 30); do
    pg_isready -q -h localhost -p "$PORT" && break
    sleep 1
done
pg_isready -q -h localhost -p "$PORT" || fail "server on port $PORT not ready after 30 s"

# 4. user and database, idempotent so that a second run reuses them
as_postgres() { "${SUDO[@]}" runuser -u postgres -- "$@"; }
as_postgres psql -p "$PORT" -v ON_ERROR_STOP=1 -qAt >&2 <<SQL || fail "could not create user $USER_NAME"
DO \$\$
BEGIN
    IF NOT EXISTS (SELECT FROM pg_roles WHERE rolname = '$USER_NAME') THEN
        CREATE ROLE "$USER_NAME" LOGIN PASSWORD '$PASSWORD';
    ELSE
        ALTER ROLE "$USER_NAME" LOGIN PASSWORD '$PASSWORD';
    END IF;
END
\$\$;
SQL
if [ "$(as_postgres psql -p "$PORT" -qAt -c "SELECT 1 FROM pg_database WHERE datname = '$DB_NAME'")" != "1" ]; then
    as_postgres createdb -p "$PORT" -O "$USER_NAME" "$DB_NAME" >&2 || fail "could not create database $DB_NAME"
fi

# the driver named explicitly: SQLAlchemy 2.1 maps a bare postgresql:// to psycopg 3
URL="postgresql+psycopg2://$USER_NAME:$PASSWORD@localhost:$PORT/$DB_NAME"
# the URL works only if a password login over TCP does (pg_hba.conf's 'host' lines)
# checked with the driver alone: this runs before the project (and SQLAlchemy) is installed
python - "$USER_NAME" "$PASSWORD" "$PORT" "$DB_NAME" >&2 <<'PY' || fail "cannot log in as $USER_NAME over TCP"
import sys
import psycopg2
user, password, port, db = sys.argv[1:]
psycopg2.connect(host="localhost", port=int(port), user=user, password=password, dbname=db,
                 connect_timeout=5).close()
PY
log "ready: database $DB_NAME on port $PORT"
echo "$URL"
