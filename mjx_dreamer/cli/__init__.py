"""The command-line programs (train, eval, dream, study, report) and what they share."""
