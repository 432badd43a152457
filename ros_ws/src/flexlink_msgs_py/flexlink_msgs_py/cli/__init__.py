"""The command line of this package: `flexlink bag` (argparse and printing only)."""
