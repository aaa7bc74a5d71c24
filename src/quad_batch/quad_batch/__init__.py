"""quad_batch: N vehicles flown in one compiled call (``kernel``, ``engine``), pinned to the scalar
cores by test_batch_conformance; campaigns of such batches on a process pool or a Dask cluster
(``campaign``)."""
