"""``rgpc replay``: placeholder wiring until recording lands (see README)."""

from .core.errors import RgpcError


def add_parser(sub):
    r = sub.add_parser('replay', help='Table 1 metrics and figures from a recorded MCAP run')
    r.add_argument('run', help='recording (.mcap)')
    r.add_argument('--json', action='store_true')
    r.add_argument('--report', help='write figures and a markdown report to this directory')
    r.add_argument('--against', help='a second recording to compare with')
    return r


def cmd_replay(args, out):
    raise RgpcError('replay: MCAP recording is not available in this build yet')
