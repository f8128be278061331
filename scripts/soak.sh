#!/usr/bin/env bash
# Soak test of the default system: `scripts/soak.sh SECONDS`.
#
# Runs config/default.toml (camera, segmentation, apf, driver) under its supervisor for
# SECONDS, kills one random stage with SIGKILL every minute and reloads the configuration
# every 30 s (alternating the live key driver.speed_scale), then reports: RSS (growth inside
# each instance, the check; start against end, information) and open file
# descriptors per process at the start and at the end, kills, restarts, reloads, deadline
# misses, and what the instance leaves behind after `dapf stop` (files of its iceoryx2
# prefix in /dev/shm and /tmp/iceoryx2, iceoryx2 nodes, processes). The report (Markdown)
# goes to stdout and to ${SOAK_REPORT:-target/soak/report.md}; the exit status is 0 when
# every check passes, 1 when one fails, 2 on wrong arguments.
#
# The instance is private: its own copy of the binaries (a rebuild during the soak does
# not touch it), its own state directory and iceoryx2 prefix (soak<pid>_), `watch = false`
# (every reload is an explicit `dapf reload`). Nothing of it is left when the script ends,
# also on Ctrl-C or an error (then, or when a check fails, the instance's logs are kept
# next to the report: target/soak/report.logs/).
#
# Schedule, seconds after the start-up has settled (SOAK_SETTLE_S, 10): reloads at 15, 45,
# 75, ...; kills at 60, 120, ...; so `soak.sh 150` makes 5 reloads and 2 kills.
# Settings (environment): SOAK_REPORT, SOAK_SEED (random victims; default the pid),
# SOAK_KILL_EVERY_S (60), SOAK_RELOAD_EVERY_S (30), SOAK_POLL_S (2), SOAK_SETTLE_S (10),
# SOAK_RSS_LIMIT_KB (1024), SOAK_NO_BUILD=1 (use target/release as it is).
set -euo pipefail
cd "$(dirname "$0")/.."

usage() {
  echo "usage: $0 SECONDS   (see the comment at the top of the script)" >&2
  exit 2
}
[[ $# -eq 1 && $1 =~ ^[0-9]+$ && $1 -gt 0 ]] || usage
duration_s=$1
kill_every_s=${SOAK_KILL_EVERY_S:-60}
reload_every_s=${SOAK_RELOAD_EVERY_S:-30}
poll_s=${SOAK_POLL_S:-2}
settle_s=${SOAK_SETTLE_S:-10}
rss_limit_kb=${SOAK_RSS_LIMIT_KB:-1024}
report=${SOAK_REPORT:-target/soak/report.md}
seed=${SOAK_SEED:-$$}
for v in kill_every_s reload_every_s poll_s settle_s rss_limit_kb seed; do
  [[ ${!v} =~ ^[0-9]+$ ]] || { echo "soak: $v must be a whole number, not '${!v}'" >&2; exit 2; }
done
(( kill_every_s > 0 && reload_every_s > 0 && poll_s > 0 )) || { echo "soak: periods must be > 0" >&2; exit 2; }
RANDOM=$seed
prefix="soak$$_"
shm_dir=/dev/shm
iox_root=/tmp/iceoryx2

if [[ ${SOAK_NO_BUILD:-0} != 1 ]]; then
  source scripts/deps.sh
  echo "soak: cargo build --release --workspace" >&2
  cargo build --release --workspace -q
fi
command -v python3 >/dev/null || { echo "soak: python3 is needed" >&2; exit 1; }

work=$(mktemp -d "${TMPDIR:-/tmp}/dapf-soak.XXXXXX")
bin=$work/bin
cfg=$work/dapf.toml
state=$work/state
dapf=$bin/dapf
started=0
keep_logs=0
mkdir -p "$bin" "$(dirname "$report")"
report_dir=$(cd "$(dirname "$report")" && pwd)
report=$report_dir/$(basename "$report")

# --- clean-up: whatever happens, the instance and its files go -------------------------
remove_prefix_files() {
  # Only files of this run's unique prefix; node directories that held its nodes.
  local f dirs=()
  if [[ -d $iox_root/nodes ]]; then
    while IFS= read -r f; do dirs+=("$(dirname "$f")"); done \
      < <(find "$iox_root/nodes" -mindepth 2 -maxdepth 2 -name "${prefix}node.details" 2>/dev/null)
  fi
  find "$shm_dir" -maxdepth 1 -name "${prefix}*" -delete 2>/dev/null || true
  [[ -d $iox_root ]] && find "$iox_root" -name "${prefix}*" -delete 2>/dev/null || true
  for f in "${dirs[@]}"; do rmdir "$f" 2>/dev/null || true; done
}

ours() {  # ours PID: the process runs one of this run's private binaries
  local exe
  exe=$(readlink "/proc/$1/exe" 2>/dev/null) || return 1
  [[ $exe == "$bin"/* ]]
}

cleanup() {
  local rc=$?
  set +e
  trap - EXIT INT TERM
  if [[ $started == 1 ]]; then
    echo "soak: stopping the instance" >&2
    timeout 60 "$dapf" stop -c "$cfg" >/dev/null 2>&1
    sleep 0.5
    if [[ -f $work/pids_seen ]]; then
      sort -u "$work/pids_seen" | while read -r p; do
        ours "$p" && kill -9 "$p" 2>/dev/null
      done
    fi
  fi
  remove_prefix_files
  (( rc == 0 )) || keep_logs=1
  if [[ $keep_logs == 1 && -d $state/log ]]; then
    rm -rf "${report%.md}.logs"
    cp -r "$state/log" "${report%.md}.logs" && echo "soak: logs kept in ${report%.md}.logs" >&2
  fi
  rm -rf "$work"
  exit "$rc"
}
trap cleanup EXIT
trap 'keep_logs=1; exit 130' INT
trap 'keep_logs=1; exit 143' TERM

# --- the helper for JSON, the configuration file and the report ------------------------
cat > "$work/soak.py" <<'PY'
import json, os, re, sys

def load(path):
    with open(path) as f:
        return json.load(f)

def rows(status):
    return {p["name"]: p for p in status["processes"]}

def set_key(path, section, key, value):
    """Replaces `key = ...` of [section] (keeping a trailing comment); fails if absent."""
    lines = open(path).read().split("\n")
    current, done = None, False
    for i, line in enumerate(lines):
        m = re.match(r"\s*\[([^\]]+)\]\s*(#.*)?$", line)
        if m:
            current = m.group(1).strip()
            continue
        m = re.match(r"(\s*%s\s*=\s*)([^#]*?)(\s*(#.*)?)$" % re.escape(key), line)
        if current == section and m and not done:
            lines[i] = m.group(1) + value + m.group(3)
            done = True
    if not done:
        sys.exit("soak: %s: no key %s in [%s]" % (path, key, section))
    tmp = path + ".tmp"
    open(tmp, "w").write("\n".join(lines))
    os.replace(tmp, path)

def get_key(path, section, key):
    current = None
    for line in open(path):
        m = re.match(r"\s*\[([^\]]+)\]\s*(#.*)?$", line)
        if m:
            current = m.group(1).strip()
            continue
        m = re.match(r"\s*%s\s*=\s*([^#]*?)\s*(#.*)?$" % re.escape(key), line)
        if current == section and m:
            return m.group(1)
    sys.exit("soak: %s: no key %s in [%s]" % (path, key, section))

COUNTERS = ("deadline_misses", "frame_misses")  # since each instance started

def track(status_path, misses_path, stage=None):
    """Per counter, process and pid, the last value seen (each instance counts from 0);
    per process, the polls that found it not healthy. stage 'baseline' also records the
    counters as they are now (the start of the soak)."""
    s = load(status_path)
    m = load(misses_path) if os.path.exists(misses_path) else {"last": {}, "baseline": {}, "unhealthy": {}}
    for name, p in rows(s).items():
        for c in COUNTERS:
            last = m["last"].setdefault(c, {}).setdefault(name, {})
            if p.get("pid") is not None and p.get(c) is not None:
                last[str(p["pid"])] = p[c]
            if stage == "baseline":
                m["baseline"].setdefault(c, {})[name] = dict(last)
        if stage != "baseline" and p["state"] != "healthy":
            m["unhealthy"][name] = m["unhealthy"].get(name, 0) + 1
    json.dump(m, open(misses_path, "w"))

def counted(m, counter, name):
    """(during the soak, since each instance started), summed over instances; None when
    the process never reported the counter."""
    last = m["last"].get(counter, {}).get(name, {})
    if not last:
        return None
    base = m["baseline"].get(counter, {}).get(name, {})
    return sum(v - base.get(pid, 0) for pid, v in last.items()), sum(last.values())

def table(headers, body):
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    out += ["| " + " | ".join(str(c) for c in row) + " |" for row in body]
    return "\n".join(out)

def read_tsv(path):
    if not os.path.exists(path):
        return []
    return [l.rstrip("\n").split("\t") for l in open(path) if l.strip()]

def read_lines(path):
    return [l.strip() for l in open(path) if l.strip()] if os.path.exists(path) else []

def report(work, out_path):
    meta = dict(l.split("=", 1) for l in read_lines(os.path.join(work, "meta")))
    rss0 = {r[0]: r for r in read_tsv(os.path.join(work, "rss_start.tsv"))}
    rss1 = {r[0]: r for r in read_tsv(os.path.join(work, "rss_end.tsv"))}
    events = read_tsv(os.path.join(work, "events.tsv"))
    m = load(os.path.join(work, "misses.json"))
    end_path = os.path.join(work, "status_end.json")
    end = load(end_path) if os.path.exists(end_path) else None
    end_rows = rows(end) if end else {}
    names = list(rows(load(os.path.join(work, "status_start.json"))).keys())
    limit = int(meta["rss_limit_kb"])

    kills = [e for e in events if e[0] == "kill"]
    reloads = [e for e in events if e[0] == "reload"]
    kills_by = {n: sum(1 for e in kills if e[2] == n) for n in names}
    restarts_by = {n: end_rows[n]["restarts"] if n in end_rows else None for n in names}
    reload_ok = sum(1 for e in reloads if e[3] == "0")
    reload_failed = len(reloads) - reload_ok
    reload_applied = sum(1 for e in reloads if e[3] == "0" and e[4] == "yes")

    def rss_cells(name):
        a, b = rss0.get(name), rss1.get(name)
        ka = int(a[2]) if a and a[2] != "-" else None
        kb = int(b[2]) if b and b[2] != "-" else None
        growth = kb - ka if ka is not None and kb is not None else None
        return a, b, ka, kb, growth

    # Within each instance (pid): from its first sample at least settle_s after it was
    # first seen (a new instance maps its shared memory in the first seconds) to its last
    # sample. A leak grows inside one instance; across instances the figures differ by
    # what each instance's pages touched, which is reported beside it as information.
    settle_ms = int(meta["settle_s"]) * 1000
    # The check is on RssAnon (the process's private memory: heap, stacks), where a leak
    # grows; RssShmem (iceoryx2's preallocated segments, counted as the process touches
    # their pages: a publisher's sample pool fills in as its slots are first used) is
    # bounded by the segments' size and reported beside it.
    series = {}
    for t, name, pid, rss, anon, shmem in read_tsv(os.path.join(work, "rss_series.tsv")):
        series.setdefault(name, {}).setdefault(pid, []).append((int(t), int(rss), int(anon), int(shmem)))
    def instance_growth(name, col):
        """(largest growth kB of column col (1 VmRSS, 2 RssAnon, 3 RssShmem), its pid,
        seconds measured, instances measured)"""
        best = None
        measured = 0
        for pid, samples in series.get(name, {}).items():
            t0 = samples[0][0]
            settled = [s for s in samples if s[0] >= t0 + settle_ms] if t0 > 0 else samples
            if len(settled) < 2:
                continue
            measured += 1
            g = settled[-1][col] - settled[0][col]
            span = (settled[-1][0] - settled[0][0]) // 1000
            if best is None or g > best[0]:
                best = (g, pid, span)
        return (best + (measured,)) if best else None

    frames_reported = any(counted(m, "frame_misses", n) is not None for n in names)
    proc_rows, growths = [], {}
    for name in ["supervisor"] + names:
        a, b, ka, kb, growth = rss_cells(name)
        inst = instance_growth(name, 2)
        inst_shm = instance_growth(name, 3)
        inst_rss = instance_growth(name, 1)
        growths[name] = inst[0] if inst else None
        if name == "supervisor":
            kills_c, restarts_c, misses, frame_misses = "-", "-", "-", "-"
            st = "running" if end else "gone"
            unhealthy = "-"
        else:
            kills_c, restarts_c = kills_by[name], restarts_by[name]
            d, f = counted(m, "deadline_misses", name), counted(m, "frame_misses", name)
            misses = "%d / %d" % d if d else "-"
            frame_misses = "%d / %d" % f if f else "-"
            st = end_rows[name]["state"] if name in end_rows else "gone"
            unhealthy = m["unhealthy"].get(name, 0)
        pid_cell = "%s → %s" % (a[1] if a else "-", b[1] if b else "-")
        fds = "%s → %s" % (a[3] if a else "-", b[3] if b else "-")
        inst_cell = ("%+d (pid %s, %d s; %d instances)" % inst) if inst else "-"
        row = [name, pid_cell, ka if ka is not None else "-", kb if kb is not None else "-",
               "%+d" % growth if growth is not None else "-", inst_cell,
               "%+d" % inst_shm[0] if inst_shm else "-", "%+d" % inst_rss[0] if inst_rss else "-",
               fds, kills_c, restarts_c, misses]
        if frames_reported:
            row.append(frame_misses)
        proc_rows.append(row + [unhealthy, st])

    shm_leaked = read_lines(os.path.join(work, "shm_leaked"))
    shm_other = read_lines(os.path.join(work, "shm_new_other"))
    iox_leaked = read_lines(os.path.join(work, "iox_leaked"))
    nodes_left = int(meta.get("nodes_left", "0"))
    procs_left = read_lines(os.path.join(work, "procs_left"))

    stage_growth = {n: g for n, g in growths.items()}
    worst = max(((g, n) for n, g in stage_growth.items() if g is not None), default=(None, "-"))
    rss_ok = all(g is not None and g <= limit for g in stage_growth.values())
    restarts_ok = all(restarts_by[n] == kills_by[n] for n in names)
    running_ok = end is not None and meta.get("aborted", "") == "" and all(
        end_rows.get(n, {}).get("state") == "healthy" and end_rows.get(n, {}).get("pid") for n in names)
    checks = [
        ("private RSS (RssAnon) growth within an instance ≤ %d kB for every process" % limit, rss_ok,
         "largest: %s %+d kB" % (worst[1], worst[0]) if worst[0] is not None else "RSS missing"),
        ("0 leaked /dev/shm files", not shm_leaked, "%d left" % len(shm_leaked)),
        ("restarts == kills (each process)", restarts_ok,
         "restarts %s, kills %d" % (sum(r or 0 for r in restarts_by.values()), len(kills))),
        ("all processes running (healthy) at the end", running_ok,
         meta.get("aborted", "") or ", ".join("%s %s" % (n, end_rows.get(n, {}).get("state", "gone")) for n in names)),
        ("every reload accepted", reload_failed == 0, "%d ok, %d failed" % (reload_ok, reload_failed)),
        ("0 iceoryx2 nodes and files of the prefix left", nodes_left == 0 and not iox_leaked,
         "%d nodes, %d files" % (nodes_left, len(iox_leaked))),
        ("no process left after `dapf stop`", not procs_left and meta.get("stop_rc") == "0",
         "stop exit %s in %s ms, %d left" % (meta.get("stop_rc"), meta.get("stop_ms"), len(procs_left))),
    ]
    passed = all(ok for _, ok, _ in checks)

    o = []
    o.append("# dapf soak report")
    o.append("")
    o.append("- commit %s%s, %s, host %s" % (meta["commit"], " (working tree modified)" if meta.get("dirty") == "1" else "",
                                           meta["date"], meta["host"]))
    o.append("- soak %s s requested, %s s run (after %s s of settling); poll every %s s; seed %s; iceoryx2 prefix `%s`"
             % (meta["duration_s"], meta["elapsed_s"], meta["settle_s"], meta["poll_s"], meta["seed"], meta["prefix"]))
    o.append("- kills: %d (%s), one every %s s; restarts: %d"
             % (len(kills), ", ".join("%s %d" % (n, k) for n, k in kills_by.items() if k) or "none",
                meta["kill_every_s"], sum(r or 0 for r in restarts_by.values())))
    o.append("- reloads (driver.speed_scale alternated, one every %s s): %d ok, %d failed; %d applied "
             "(every process on the new configuration generation within 5 s)"
             % (meta["reload_every_s"], reload_ok, reload_failed, reload_applied))
    o.append("- leaked /dev/shm files: %d; iceoryx2 nodes left: %d; other iceoryx2 files of the prefix left: %d"
             % (len(shm_leaked), nodes_left, len(iox_leaked)))
    o.append("")
    o.append("## Processes")
    o.append("")
    o.append("RSS (VmRSS) at the start (after settling) and at the end (before `dapf stop`); a killed "
             "process is measured on its current instance, so start → end compares two instances "
             "(information). The check is the largest growth of private memory (RssAnon: heap, stacks) "
             "inside one instance (pid): from its first sample %s s after it appeared to its last sample, "
             "with how long that was measured and over how many instances. Beside it, the largest growth of the shared memory "
             "an instance touched (RssShmem: iceoryx2's preallocated segments, whose pages count once "
             "first used, bounded by their size) and VmRSS (both together) over the same interval. Misses:" % meta["settle_s"] + " during the soak / since each "
             "instance started, summed over its instances. Unhealthy: polls that found it not healthy "
             "(outside the recovery after a kill).")
    o.append("")
    headers = ["process", "pid start → end", "RSS start kB", "RSS end kB", "start → end kB",
               "largest RssAnon growth in one instance kB", "largest RssShmem growth kB",
               "largest VmRSS growth kB", "fds start → end",
               "kills", "restarts", "deadline misses"]
    if frames_reported:
        headers.append("frame misses")
    o.append(table(headers + ["unhealthy", "state at end"], proc_rows))
    o.append("")
    o.append("## Events")
    o.append("")
    ev_rows = []
    for e in events:
        if e[0] == "kill":
            ev_rows.append([e[1], "kill -9", "%s pid %s" % (e[2], e[3]),
                            "restarted as pid %s, healthy after %s ms" % (e[4], e[5]) if e[4] != "-" else
                            "NOT healthy again within %s ms" % e[5]])
        else:
            ev_rows.append([e[1], "reload", "driver.speed_scale = %s" % e[2],
                            "exit %s%s: %s" % (e[3], ", applied" if e[4] == "yes" else ", NOT applied", e[5])])
    o.append(table(["t s", "event", "what", "result"], ev_rows) if ev_rows else "none")
    o.append("")
    o.append("## Left after `dapf stop`")
    o.append("")
    o.append("- /dev/shm files of the prefix: %s" % (", ".join("`%s`" % f for f in shm_leaked) or "none"))
    o.append("- iceoryx2 nodes of the prefix (%s/nodes/*/%snode.details): %d" % (meta["iox_root"], meta["prefix"], nodes_left))
    o.append("- other files of the prefix under %s: %s" % (meta["iox_root"], ", ".join("`%s`" % f for f in iox_leaked) or "none"))
    o.append("- processes: %s" % (", ".join(procs_left) or "none"))
    if shm_other:
        o.append("- new /dev/shm files of other prefixes (other instances on this machine; not counted): %s"
                 % ", ".join("`%s`" % f for f in shm_other))
    o.append("")
    o.append("## Verdict")
    o.append("")
    for what, ok, detail in checks:
        o.append("- %s %s (%s)" % ("PASS" if ok else "FAIL", what, detail))
    o.append("")
    o.append("**%s**" % ("PASS" if passed else "FAIL"))
    text = "\n".join(o) + "\n"
    open(out_path, "w").write(text)
    sys.stdout.write(text)
    return 0 if passed else 1

cmd, args = sys.argv[1], sys.argv[2:]
if cmd == "ready":  # all processes healthy, the supervisor running
    s = load(args[0])
    ok = s["supervisor"]["phase"] == "running" and s["processes"] and all(
        p["state"] == "healthy" and p.get("pid") for p in s["processes"])
    sys.exit(0 if ok else 1)
elif cmd == "pids":
    s = load(args[0])
    print("supervisor", s["supervisor"]["pid"])
    for p in s["processes"]:
        print(p["name"], p["pid"] if p.get("pid") else "-")
elif cmd == "names":
    print(" ".join(p["name"] for p in load(args[0])["processes"]))
elif cmd == "row":
    p = rows(load(args[0]))[args[1]]
    print(p["pid"] if p.get("pid") else "-", p["state"], p["restarts"])
elif cmd == "generation":  # the supervisor's generation, and whether every process runs it
    s = load(args[0])
    g = s["supervisor"]["config_generation"]
    print(g, "yes" if all(p.get("config_generation") == g for p in s["processes"]) else "no")
elif cmd == "setkey":
    set_key(*args)
elif cmd == "getkey":
    print(get_key(*args))
elif cmd == "track":
    track(*args)
elif cmd == "report":
    sys.exit(report(*args))
else:
    sys.exit("soak.py: unknown command " + cmd)
PY
py() { python3 "$work/soak.py" "$@"; }

now_ms() { local t=${EPOCHREALTIME//[.,]/}; echo $((t / 1000)); }

status_to() {  # status_to FILE: the status JSON, or non-zero when no supervisor answers
  "$dapf" status --json -c "$cfg" > "$1.tmp" 2>/dev/null && mv "$1.tmp" "$1"
}

record_pids() {  # every pid seen, for the clean-up
  py pids "$1" | awk '$2 != "-" { print $2 }' >> "$work/pids_seen"
}

sample() {  # sample STATUS OUT: name pid VmRSS_kB fds, supervisor first
  local name pid rss fds
  : > "$2"
  while read -r name pid; do
    rss=- fds=-
    if [[ $pid != - && -r /proc/$pid/status ]]; then
      rss=$(awk '/^VmRSS:/ { print $2 }' "/proc/$pid/status" 2>/dev/null || true)
      fds=$(find "/proc/$pid/fd" -mindepth 1 -maxdepth 1 2>/dev/null | wc -l)
      [[ -n $rss ]] || rss=-
    fi
    printf '%s\t%s\t%s\t%s\n' "$name" "$pid" "$rss" "$fds" >> "$2"
  done < <(py pids "$1")
}

sample_series() {  # sample_series STATUS ELAPSED_MS: appends "ms name pid VmRSS RssAnon RssShmem" (kB)
  local name pid mem
  while read -r name pid; do
    [[ $pid != - && -r /proc/$pid/status ]] || continue
    mem=$(awk '/^VmRSS:/ { r = $2 } /^RssAnon:/ { a = $2 } /^RssShmem:/ { s = $2 }
               END { if (r != "") print r "\t" a "\t" s }' "/proc/$pid/status" 2>/dev/null || true)
    [[ -n $mem ]] && printf '%s\t%s\t%s\t%s\n' "$2" "$name" "$pid" "$mem" >> "$work/rss_series.tsv"
  done < <(py pids "$1")
}

wait_ready() {  # wait_ready SECONDS: until every process is healthy
  local deadline=$(( $(now_ms) + $1 * 1000 ))
  while (( $(now_ms) < deadline )); do
    if status_to "$work/st.json" && py ready "$work/st.json"; then return 0; fi
    sleep 0.2
  done
  return 1
}

# --- the private instance ---------------------------------------------------------------
while IFS= read -r f; do cp "$f" "$bin/"; done \
  < <(find target/release -maxdepth 1 -type f -name 'dapf*' -perm -u+x)
[[ -x $dapf ]] || { echo "soak: target/release/dapf missing" >&2; exit 1; }
cp config/default.toml "$cfg"
py setkey "$cfg" supervisor state_dir "\"$state\""
py setkey "$cfg" supervisor iceoryx2_prefix "\"$prefix\""
py setkey "$cfg" supervisor watch false
"$dapf" config check "$cfg" >&2
speed_orig=$(py getkey "$cfg" driver speed_scale)
speed_alt=0.9
[[ $speed_orig != "$speed_alt" ]] || speed_alt=0.8

ls -1A "$shm_dir" | sort > "$work/shm_before"
if [[ -n $(find "$shm_dir" "$iox_root" -name "${prefix}*" 2>/dev/null | head -n 1) ]]; then
  echo "soak: files of the prefix $prefix exist before the start" >&2
  exit 1
fi

echo "soak: starting (state $state, prefix $prefix)" >&2
started=1
"$dapf" start -c "$cfg" >&2
wait_ready 60 || { echo "soak: the processes did not all become healthy" >&2; keep_logs=1; exit 1; }
sleep "$settle_s"
wait_ready 30 || { echo "soak: not all healthy after settling" >&2; keep_logs=1; exit 1; }
cp "$work/st.json" "$work/status_start.json"
record_pids "$work/status_start.json"
sample "$work/status_start.json" "$work/rss_start.tsv"
py track "$work/status_start.json" "$work/misses.json" baseline
sample_series "$work/status_start.json" 0
read -r -a stages <<< "$(py names "$work/status_start.json")"
: > "$work/events.tsv"

# --- the soak ---------------------------------------------------------------------------
do_kill() {  # do_kill ELAPSED_S
  local victim pid state restarts t0 new=- rec
  victim=${stages[RANDOM % ${#stages[@]}]}
  status_to "$work/st.json" || return 1
  py track "$work/st.json" "$work/misses.json"  # the victim's counter up to now
  read -r pid state restarts < <(py row "$work/st.json" "$victim")
  if [[ $pid == - ]] || ! ours "$pid"; then
    echo "soak: $victim has no process of ours to kill (pid $pid, $state)" >&2
    printf 'kill\t%s\t%s\t%s\t-\t0\n' "$1" "$victim" "$pid" >> "$work/events.tsv"
    return 0
  fi
  echo "soak: t=$1 s kill -9 $victim ($pid)" >&2
  t0=$(now_ms)
  kill -9 "$pid"
  rec=-1
  while (( $(now_ms) - t0 < 30000 )); do
    if status_to "$work/st.json"; then
      local p s r
      read -r p s r < <(py row "$work/st.json" "$victim")
      if [[ $p != - && $p != "$pid" && $s == healthy ]]; then
        new=$p rec=$(( $(now_ms) - t0 ))
        record_pids "$work/st.json"
        break
      fi
    fi
    sleep 0.05
  done
  (( rec >= 0 )) || rec=$(( $(now_ms) - t0 ))
  printf 'kill\t%s\t%s\t%s\t%s\t%s\n' "$1" "$victim" "$pid" "$new" "$rec" >> "$work/events.tsv"
}

reloads=0
do_reload() {  # do_reload ELAPSED_S
  local value out rc gen_before gen all applied=no t0
  reloads=$((reloads + 1))
  if (( reloads % 2 == 1 )); then value=$speed_alt; else value=$speed_orig; fi
  status_to "$work/st.json" || return 1
  read -r gen_before _ < <(py generation "$work/st.json")
  py setkey "$cfg" driver speed_scale "$value"
  if out=$("$dapf" reload -c "$cfg" 2>&1); then rc=0; else rc=$?; fi
  out=${out//$'\n'/ }
  out=${out//$'\t'/ }
  t0=$(now_ms)
  if [[ $rc == 0 ]]; then
    while (( $(now_ms) - t0 < 5000 )); do
      if status_to "$work/st.json"; then
        read -r gen all < <(py generation "$work/st.json")
        if (( gen > gen_before )) && [[ $all == yes ]]; then applied=yes; break; fi
      fi
      sleep 0.05
    done
  fi
  echo "soak: t=$1 s reload driver.speed_scale=$value: exit $rc, applied $applied" >&2
  printf 'reload\t%s\t%s\t%s\t%s\t%s\n' "$1" "$value" "$rc" "$applied" "$out" >> "$work/events.tsv"
}

aborted=""
begin=$(now_ms)
next_reload=$(( reload_every_s * 500 ))
next_kill=$(( kill_every_s * 1000 ))
next_poll=0
failures=0
while :; do
  el=$(( $(now_ms) - begin ))
  (( el < duration_s * 1000 )) || break
  if (( el >= next_reload )); then
    do_reload "$((el / 1000))" || { aborted="the supervisor stopped answering"; break; }
    next_reload=$(( next_reload + reload_every_s * 1000 ))
  fi
  el=$(( $(now_ms) - begin ))
  if (( el >= next_kill && el < duration_s * 1000 )); then
    do_kill "$((el / 1000))" || { aborted="the supervisor stopped answering"; break; }
    next_kill=$(( next_kill + kill_every_s * 1000 ))
  fi
  el=$(( $(now_ms) - begin ))
  if (( el >= next_poll )); then
    if status_to "$work/st.json"; then
      failures=0
      py track "$work/st.json" "$work/misses.json"
      record_pids "$work/st.json"
      sample_series "$work/st.json" "$el"
    else
      failures=$((failures + 1))
      if (( failures >= 3 )); then aborted="the supervisor stopped answering at t=$((el / 1000)) s"; break; fi
    fi
    next_poll=$(( el + poll_s * 1000 ))
  fi
  # Sleep until the next thing to do (at most a poll period).
  el=$(( $(now_ms) - begin ))
  wake=$next_poll
  (( next_reload < wake )) && wake=$next_reload
  (( next_kill < wake )) && wake=$next_kill
  (( duration_s * 1000 < wake )) && wake=$(( duration_s * 1000 ))
  nap=$(( wake - el ))
  (( nap > 0 )) && sleep "$((nap / 1000)).$(printf '%03d' $((nap % 1000)))"
done
elapsed_s=$(( ($(now_ms) - begin) / 1000 ))
[[ -n $aborted ]] && echo "soak: run ended early: $aborted" >&2

# --- the end: status, RSS, stop, what is left -------------------------------------------
if [[ -z $aborted ]]; then
  wait_ready 30 || echo "soak: not every process is healthy at the end" >&2
fi
if status_to "$work/st.json"; then
  cp "$work/st.json" "$work/status_end.json"
  record_pids "$work/status_end.json"
  py track "$work/status_end.json" "$work/misses.json"
  sample "$work/status_end.json" "$work/rss_end.tsv"
  sample_series "$work/status_end.json" "$(( $(now_ms) - begin ))"
fi

echo "soak: dapf stop" >&2
t0=$(now_ms)
if timeout 120 "$dapf" stop -c "$cfg" >&2; then stop_rc=0; else stop_rc=$?; fi
stop_ms=$(( $(now_ms) - t0 ))
started=0
sleep 1
: > "$work/procs_left"
sort -u "$work/pids_seen" | while read -r p; do
  if ours "$p"; then echo "$(basename "$(readlink "/proc/$p/exe")") pid $p" >> "$work/procs_left"; fi
done
if [[ -s $work/procs_left ]]; then  # make sure they go; they are reported
  sort -u "$work/pids_seen" | while read -r p; do ours "$p" && kill -9 "$p" 2>/dev/null || true; done
fi

ls -1A "$shm_dir" | sort > "$work/shm_after"
grep -F -- "$prefix" "$work/shm_after" | grep -E "^${prefix}" > "$work/shm_leaked" || true
comm -13 "$work/shm_before" "$work/shm_after" | { grep -vE "^${prefix}" || true; } > "$work/shm_new_other"
nodes_left=0
: > "$work/iox_leaked"
if [[ -d $iox_root ]]; then
  nodes_left=$(find "$iox_root/nodes" -mindepth 2 -maxdepth 2 -name "${prefix}node.details" 2>/dev/null | wc -l)
  find "$iox_root" -name "${prefix}*" ! -name "${prefix}node.details" 2>/dev/null \
    | sed "s|^$iox_root/||" | sort > "$work/iox_leaked"
fi

commit=unknown dirty=0
if commit=$(git rev-parse --short HEAD 2>/dev/null); then
  git diff --quiet HEAD -- 2>/dev/null || dirty=1
else
  commit=unknown
fi
{
  echo "commit=$commit"
  echo "dirty=$dirty"
  echo "date=$(date -u +%Y-%m-%dT%H:%M:%SZ)"
  echo "host=$(uname -n) ($(nproc) CPUs)"
  echo "duration_s=$duration_s"
  echo "elapsed_s=$elapsed_s"
  echo "settle_s=$settle_s"
  echo "poll_s=$poll_s"
  echo "seed=$seed"
  echo "prefix=$prefix"
  echo "kill_every_s=$kill_every_s"
  echo "reload_every_s=$reload_every_s"
  echo "rss_limit_kb=$rss_limit_kb"
  echo "aborted=$aborted"
  echo "stop_rc=$stop_rc"
  echo "stop_ms=$stop_ms"
  echo "nodes_left=$nodes_left"
  echo "iox_root=$iox_root"
} > "$work/meta"

if py report "$work" "$report"; then verdict=0; else verdict=1; fi
echo "soak: report written to $report" >&2
exit "$verdict"
