"""One module per ``python -m ifig_bench`` command; see ifig_bench/cli.py."""
