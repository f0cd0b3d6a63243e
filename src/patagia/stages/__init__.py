"""The stage drivers: a config, a run folder and an evaluator in, a result out.
No argparse: the command line calls these as a library user would."""
