#!/usr/bin/env bash
# gateway + a remote monitor on loopback, stopped together on SIGINT
ns=$1; out=$2; port=$((17000 + RANDOM % 2000))
${BIN_DIR:-$(dirname "$0")/../target/release}/armctl gateway --namespace "$ns" --listen tcp/127.0.0.1:$port > "$out/gw.log" 2>&1 &
g=$!
sleep 1
${BIN_DIR:-$(dirname "$0")/../target/release}/armctl --remote tcp/127.0.0.1:$port monitor > "$out/mon.log" 2>&1 &
m=$!
trap 'kill -INT $m $g 2>/dev/null; wait $m $g; exit 0' INT TERM
wait
