"""RQ workers and the job functions they run (the pipeline is loaded once per process)."""
