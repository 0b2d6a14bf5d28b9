# Local parallel jobs through joblib: hydra/launcher=local (pip install -e ".[sweep]").
# On 2 cores keep n_jobs * torch_threads <= 2.
defaults:
  - joblib
n_jobs: 2
