"""Pretrain the two background autoencoders (SII-C1a).

Same flags as ``python -m fixrl.pretrain`` (``--help``).
"""

from fixrl.pretrain.__main__ import main

if __name__ == "__main__":
    main()
