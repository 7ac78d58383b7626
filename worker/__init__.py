"""The Celery worker: takes job ids from the queue, runs ``treeskel.pipeline.run``, stores the result files."""
