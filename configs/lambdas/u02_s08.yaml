# @package learner
# (lambda_u, lambda_s) = (0.2, 0.8): the unsupervised and supervised strengths of eq. lambdas, set as a pair
# (the paper's Fig. lambdas sweeps pairs; Hydra's basic sweeper forms only products of single keys).
lambda_u: 0.2
lambda_s: 0.8
