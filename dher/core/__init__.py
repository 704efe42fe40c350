"""What every layer of dher shares: documented config fields and flags (``fields``), networks
(``nets``), normalisers, run folders and their files (``runio``), what both trainers log
(``lifecycle``), divergence guards (``guards``), Decayed-HER's arithmetic (``decay``) and the
protocols of learners, corrections and selectors (``protocols``)."""
