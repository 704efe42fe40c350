"""Several runs at once: ``dher compare`` (online variants x seeds, ``online``), ``dher
offline-compare`` (``offline``) and the pool both run on (local processes or Ray, ``pool``)."""
