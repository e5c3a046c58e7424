"""Stage 5: learning: training data, fitting, model files, correlations, evaluation, the paper's
figures and reports."""
