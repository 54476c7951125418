"""The motion feature extractor behind the benchmark's FID (`models.fid.encoder`)."""
