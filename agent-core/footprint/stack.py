#!/usr/bin/env python3
"""Worst-case stack of a function: its own frame (from -Z emit-stack-sizes) plus the deepest chain of
direct callees (from the disassembly). Indirect calls are reported, not followed.
usage: stack.py ELF ROOT_SYMBOL"""
import re, subprocess, sys

elf, root = sys.argv[1], sys.argv[2]
sizes = {}
out = subprocess.run(["llvm-readobj", "--stack-sizes", elf], capture_output=True, text=True).stdout
for fn, sz in re.findall(r"Functions: \[(.*?)\]\s*Size: (0x[0-9A-Fa-f]+)", out):
    for f in fn.split(", "):
        sizes[f] = int(sz, 16)
dis = subprocess.run(["llvm-objdump", "-d", "--no-show-raw-insn", elf], capture_output=True, text=True).stdout
calls, cur, indirect = {}, None, {}
for line in dis.splitlines():
    m = re.match(r"^[0-9a-f]+ <(.*)>:$", line)
    if m:
        if m.group(1).startswith("$"):
            continue  # ARM mapping symbol ($t / $d), not a function
        cur = m.group(1); calls.setdefault(cur, set()); continue
    if cur is None: continue
    m = re.search(r"\s(bl|blx|b\.w|b|jal|call|jalr)\s+(?:0x)?[0-9a-f]+\s+<([^>+]+)(\+0x[0-9a-f]+)?>", line)
    if m and m.group(2) != cur and not m.group(2).startswith("$"):
        calls[cur].add(m.group(2))
    elif re.search(r"\s(blx|jalr)\s+(r\d+|ra|[a-z]\d)\b", line):
        indirect[cur] = indirect.get(cur, 0) + 1

cycles = []
def worst(f, path=()):
    if f in path:
        cycles.append(path[path.index(f):] + (f,))
        return (0, [f"{f} (recursion, not followed)"])
    best = (0, [])
    for c in sorted(calls.get(f, ())):
        w = worst(c, path + (f,))
        if w[0] > best[0]: best = w
    return (sizes.get(f, 0) + best[0], [f"{f} ({sizes.get(f, 0)} B)"] + best[1])

total, chain = worst(root)
if cycles: print("recursion found (bound not proven):", cycles[:3])
missing = [f for f in calls if f not in sizes]
if missing: print("functions without a stack-size record:", missing[:10])
print(f"worst-case stack of {root}: {total} bytes")
for c in chain: print("  ", c)
print("functions with indirect calls:", {k: v for k, v in indirect.items() if v})
