#!/usr/bin/python3
"""Replays a CachingCpuAllocator trace (M3VS_ALLOC_TRACE=<file>) under other placement rules.

The trace has one line per large block: "A <address> <bytes> hit|miss" and "F <address> <bytes>".
Blocks are identified by address while they live, so a replay needs no addresses of its own.
For each rule and minimum segment size the replay models the allocator as built: segments of
max(request, segment size), blocks split from the front of a free block, free neighbours merged
within a segment, nothing unmapped. It prints the peak mapped memory (what the allocator holds
after the warm-up step) and the number of segments mapped.

Rules: first-fit (the allocator's: the first free block that holds the request, oldest segment
first, then by address) and best-fit (the smallest such block, then the oldest segment).

  /usr/bin/python3 tools/alloc_replay.py trace.txt --segment-mib 0,256,512,1024 [--json out.json]
"""
import argparse
import json
import os
import sys

MIB = 1 << 20


def read_trace(path):
    """[(kind, block id, bytes)] with kind 'A' or 'F'; frees of unknown blocks are dropped."""
    events, live, next_id = [], {}, 0
    with open(path) as f:
        for number, line in enumerate(f, 1):
            fields = line.split()
            if not fields:
                continue
            if fields[0] == 'A' and len(fields) >= 3:
                live[fields[1]] = next_id
                events.append(('A', next_id, int(fields[2])))
                next_id += 1
            elif fields[0] == 'F' and len(fields) >= 2:
                if fields[1] in live:
                    events.append(('F', live.pop(fields[1]), 0))
            else:
                raise ValueError('%s:%d: not a trace line: %r' % (path, number, line))
    return events


def replay(events, rule, segment_bytes):
    """Peak mapped bytes and segments mapped for `rule` ('first-fit' or 'best-fit')."""
    # Blocks are [segment, offset, size, free]; each segment's list is in address order.
    segments = []  # per segment: list of blocks
    where = {}  # block id -> (segment, offset)
    mapped = peak = 0
    for kind, block_id, size in events:
        if kind == 'A':
            best = None
            for s, blocks in enumerate(segments):
                for i, (offset, bsize, free) in enumerate(blocks):
                    if not free or bsize < size:
                        continue
                    if rule == 'first-fit':
                        best = (s, i)
                        break
                    if best is None or bsize < segments[best[0]][best[1]][1]:
                        best = (s, i)
                if best is not None and rule == 'first-fit':
                    break
            if best is None:
                span = max(size, segment_bytes)
                segments.append([[0, span, True]])
                mapped += span
                peak = max(peak, mapped)
                best = (len(segments) - 1, 0)
            s, i = best
            offset, bsize, _ = segments[s][i]
            segments[s][i] = [offset, size, False]
            if bsize > size:
                segments[s].insert(i + 1, [offset + size, bsize - size, True])
            where[block_id] = (s, offset)
        else:
            s, offset = where.pop(block_id)
            blocks = segments[s]
            i = next(k for k, b in enumerate(blocks) if b[0] == offset)
            blocks[i][2] = True
            if i + 1 < len(blocks) and blocks[i + 1][2]:
                blocks[i][1] += blocks.pop(i + 1)[1]
            if i > 0 and blocks[i - 1][2]:
                blocks[i - 1][1] += blocks.pop(i)[1]
    return peak, len(segments)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('trace')
    parser.add_argument('--segment-mib', default='0,256,512,1024',
                        help='minimum segment sizes to try, MiB (0 = exactly the request)')
    parser.add_argument('--json', help='also write the results here')
    args = parser.parse_args()
    try:
        events = read_trace(args.trace)
        sizes = [int(v) for v in args.segment_mib.split(',')]
    except (OSError, ValueError) as e:
        print('alloc_replay: %s' % e, file=sys.stderr)
        return 1
    live = peak_live = 0
    sizes_of = {}
    for kind, block_id, size in events:
        if kind == 'A':
            sizes_of[block_id] = size
            live += size
            peak_live = max(peak_live, live)
        else:
            live -= sizes_of[block_id]
    results = []
    print('%s: %d events, live peak %.0f MiB' % (args.trace, len(events), peak_live / MIB))
    print('%-10s %12s %16s %9s' % ('rule', 'segment MiB', 'peak mapped MiB', 'segments'))
    for rule in ('first-fit', 'best-fit'):
        for mib in sizes:
            peak, count = replay(events, rule, mib * MIB)
            results.append({'rule': rule, 'segment_mib': mib, 'peak_mapped_bytes': peak,
                            'segments': count})
            print('%-10s %12d %16.0f %9d' % (rule, mib, peak / MIB, count))
    if args.json:
        with open(args.json + '.tmp', 'w') as f:
            json.dump({'trace': args.trace, 'peak_live_bytes': peak_live, 'results': results}, f,
                      indent=1)
        os.replace(args.json + '.tmp', args.json)
    return 0


if __name__ == '__main__':
    sys.exit(main())
