"""The many-run engine's parts: the compact ledger of finished runs (ledger)."""
