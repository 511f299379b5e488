"""`python -m ropedyn COMMAND ...`, the `ropedyn` command as a module.

torchrun starts workers with `python -m MODULE`, so this is what makes
`torchrun --nproc-per-node 2 -m ropedyn train ...` work (`ropedyn.distributed.torch_ddp`)."""

import sys

from ropedyn.cli import main

if __name__ == "__main__":
    sys.exit(main())
