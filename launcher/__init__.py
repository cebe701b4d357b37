"""Start the stack as separate processes, stream their logs with a prefix each, stop them together.

``python -m launcher STACK.toml`` (or ``--proc NAME='COMMAND'`` on the command line). When any
process exits, or on Ctrl-C / SIGTERM, every other process is stopped: SIGINT, then SIGTERM, then
SIGKILL after a grace period, to the whole process group of each child, so nothing is orphaned
(children also get SIGKILL from the kernel if the launcher itself dies: ``PR_SET_PDEATHSIG``).
The exit code is 0 only if the process marked ``main`` exited 0 (or, with no ``main``, if the
launcher was stopped by a signal with every process exiting cleanly); otherwise it is the first
failing process's code (or 1).
"""

from launcher.spec import LaunchError, ProcessSpec, StackSpec, load_stack
from launcher.supervisor import Supervisor, run_stack

__all__ = ["LaunchError", "ProcessSpec", "StackSpec", "Supervisor", "load_stack", "run_stack"]
