"""The flexlink command: argparse and printing only."""
