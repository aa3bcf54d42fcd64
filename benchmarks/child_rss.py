"""The peak-memory helper the benchmarks' child processes run (its source is pasted into
their scripts, which run with ``python -c``)."""

PEAK_RSS = '''
import json, resource, sys, time
from pathlib import Path
def peak_rss(usage):
    # this process's peak RSS (bytes): VmHWM, which exec resets (on Linux ru_maxrss keeps
    # the spawning process's); ru_maxrss where there is no /proc
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return usage.ru_maxrss * 1024
'''
