"""``python -m ellipca_cli``."""

from .cli import main

if __name__ == "__main__":
    main()
