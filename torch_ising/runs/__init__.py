"""What every long run shares: its errors, memory checks, the folder lock, guarded output
folders, checkpoints, the stage cache, and shards with their executors (in process, local
workers or a Dask cluster)."""
