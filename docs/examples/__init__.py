"""Examples of using prl from outside: docs/examples/mine.py trains a policy on prl.env and flies it distributed."""
