"""Search: the paper's generational GA, generic over the individual (`ga`), and
the optimisers over real vectors behind one ask/tell interface (`optimizer`:
`vector_ga.VectorGA`, `cmaes.CMAES`). Knows no physics."""
