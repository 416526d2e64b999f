"""Composing one run (a bench run, the outputs of a run): no argparse, no printing."""
