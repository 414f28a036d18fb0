import os
import sys

from .cli import main

code = main()
# pythonfmu 0.7 frees its interpreter state from a library destructor after the C++
# static destructors have already run (a use-after-free at process exit, seen with
# valgrind), which now and then aborts the process after the work is done.  All
# output is written: flush and leave without running C-level exit handlers.
sys.stdout.flush()
sys.stderr.flush()
os._exit(code)
