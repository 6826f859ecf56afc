"""``ros2 run drone_density_ros bag_check BAG [--recover OUT]``: is a bag complete, and what can be read from it?

Reads the bag record by record (no ROS needed) and prints whether it is complete or truncated
(a killed recorder, a full disk), the readable messages per topic, and for a truncated bag what
was lost: the unreadable tail of the file, where the readable data ends in log time, and what
the last provisional ``metadata.yaml`` claimed. ``--recover OUT`` rewrites every readable
message into a new, complete bag folder. Exit status: 0 complete, 1 truncated or damaged
(also after a successful ``--recover``: it describes the input), 2 bad input.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..io import BagReadError, BagWriteError, CheckReport, check_bag, recover_bag
from ..io.bag_files import bag_files, metadata_or_none
from ..io.mcap_scan import McapScanner
from .common import cli_main, dump_json

__all__ = ['build_parser', 'lost_report', 'main', 'entry']


def build_parser() -> argparse.ArgumentParser:
    """The command-line options of ``bag_check``."""
    p = argparse.ArgumentParser(
        prog='bag_check', description=__doc__.split('\n\n')[0].replace('``', ''),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='examples:\n'
               '  bag_check bags/run1                      # report; exit 0 if complete\n'
               '  bag_check bags/run1 --recover bags/run1_fixed\n'
               '  bag_check bags/run1/run1_0.mcap --json')
    p.add_argument('bag', help='bag folder (with metadata.yaml) or .mcap file')
    p.add_argument('--recover', metavar='OUT', help='write every readable message to this new bag folder (must not exist)')
    p.add_argument('--no-decode', action='store_true', help='count whole messages without decoding them (faster)')
    p.add_argument('--json', action='store_true', help='print the report as JSON')
    return p


def lost_report(path: str | Path, report: CheckReport) -> list[str]:
    """What a truncated or damaged bag lost, in words.

    Parameters
    ----------
    path : str or pathlib.Path
        The bag folder or file that was checked.
    report : CheckReport
        Its :func:`~drone_density_ros.io.check_bag` report.

    Returns
    -------
    list of str
        Lines: unreadable bytes, where the readable data ends [s of log time], the counts the last
        provisional ``metadata.yaml`` claimed; empty for a complete bag.
    """
    if report.complete:
        return []
    lines = []
    tail = report.size - report.readable_bytes
    if tail > 0:
        lines.append(f'lost: the last {tail} of {report.size} bytes are not whole records (cut off while being written); '
                     'whatever they held is gone')
    if report.corrupt_chunks:
        lines.append(f'lost: {report.corrupt_chunks} corrupt chunks were skipped')
    last = None
    for f in bag_files(path):
        for _, _, message in McapScanner(f).messages():
            last = message.log_time if last is None else max(last, message.log_time)
    if report.truncated:
        after = f'logged after {last * 1e-9:.3f} s (the last readable log time)' if last is not None else 'of the whole recording'
        lines.append(f'lost: the messages of the chunk still open when the writer stopped, {after}; '
                     'with the recorder at most its max_chunk_age_s of data')
    elif last is not None:
        lines.append(f'readable data ends at log time {last * 1e-9:.3f} s')
    meta = metadata_or_none(path)
    if meta and report.truncated:
        claimed = {t['topic_metadata']['name']: int(t['message_count']) for t in meta.get('topics_with_message_count') or []}
        parts = [f'{topic} {n}' for topic, n in sorted(claimed.items())]
        lines.append('metadata.yaml (last provisional update) counted: ' + (', '.join(parts) or 'no messages'))
    for topic in sorted(report.types):
        if report.undecodable.get(topic):
            lines.append(f'lost: {report.undecodable[topic]} undecodable messages on {topic}')
    return lines


@cli_main
def main(argv) -> int:
    """Run ``bag_check``; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        report = check_bag(args.bag, decode=not args.no_decode)
        lost = lost_report(args.bag, report)
    except BagReadError as exc:
        print(f'error: bag_check: {exc}', file=sys.stderr)
        return 2
    if args.json:
        out = {k: getattr(report, k) for k in ('path', 'files', 'complete', 'truncated', 'has_summary', 'messages', 'types',
                                                'undecodable', 'expected', 'chunks', 'corrupt_chunks', 'readable_bytes',
                                                'size', 'problems')}
        out['lost'] = lost
    else:
        print(report)
        for line in lost:
            print(f'  {line}')
    if args.recover:
        try:
            fixed = recover_bag(args.bag, args.recover)
        except (BagReadError, BagWriteError) as exc:
            print(f'error: bag_check: recovery failed: {exc}', file=sys.stderr)
            return 2
        if args.json:
            out['recovered'] = {'path': fixed.path, 'complete': fixed.complete, 'messages': fixed.messages}
        else:
            state = 'complete' if fixed.complete else 'NOT complete'
            print(f'recovered {fixed.message_count} messages on {len(fixed.types)} topics to {fixed.path} ({state})')
    elif not report.complete and not args.json:
        print(f'  recover with: bag_check {args.bag} --recover NEW_FOLDER')
    if args.json:
        print(dump_json(out))
    return 0 if report.complete else 1


entry = main.entry
