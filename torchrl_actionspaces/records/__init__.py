"""A run's records as the recipes write and the studies publish them, and the measures
on them: the episode log (`episodes`), the compact published record (`compact`), steps to
the criterion and bootstrap intervals (`measure`). Imports nothing of the package but
`errors`, so training, the studies and the analysis all read them."""
