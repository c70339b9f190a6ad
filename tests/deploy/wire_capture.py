#!/usr/bin/python3
"""Counts the UDP packets on the loopback interface to or from the RTPS ports of some DDS
domains, and how many of them hold a byte string in clear (root: an AF_PACKET socket).

    wire_capture.py OUT.json MARKER DOMAIN...

Runs until SIGTERM, then writes {"<domain>": {"packets": N, "with_marker": M}} to OUT.json.
RTPS ports of domain d: 7400 + 250 d ... + 249 (port base 7400, domain gain 250)."""
import json
import signal
import socket
import sys

out, marker, domains = sys.argv[1], sys.argv[2].encode(), [int(d) for d in sys.argv[3:]]
ranges = {d: (7400 + 250 * d, 7400 + 250 * d + 249) for d in domains}
count = {d: {"packets": 0, "with_marker": 0} for d in domains}
stop = False


def on_term(*_):
    global stop
    stop = True


signal.signal(signal.SIGTERM, on_term)
s = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(0x0003))  # ETH_P_ALL
s.bind(("lo", 0))
s.settimeout(0.2)
with open(out + ".ready", "w") as f:
    f.write("ready\n")
while not stop:
    try:
        frame = s.recv(70000)
    except socket.timeout:
        continue
    except InterruptedError:
        continue
    ip = frame[14:]  # loopback frames carry a (zero) Ethernet header
    if len(ip) < 28 or ip[0] >> 4 != 4 or ip[9] != 17:
        continue
    ihl = (ip[0] & 0x0F) * 4
    dport = int.from_bytes(ip[ihl + 2:ihl + 4], "big")
    # By destination only: every RTPS packet goes to a port of its domain, while its source
    # port is the kernel's ephemeral choice (32768-60999), which for a domain above 101 lies
    # in another domain's range (the sign domain's packets were counted as encrypt's).
    for d, (lo, hi) in ranges.items():
        if lo <= dport <= hi:
            count[d]["packets"] += 1
            if marker in ip[ihl + 8:]:
                count[d]["with_marker"] += 1
            break
with open(out, "w") as f:
    json.dump({str(d): c for d, c in count.items()}, f)
