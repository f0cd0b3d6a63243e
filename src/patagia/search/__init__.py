"""Search: the paper's generational GA, generic over the individual. Knows no physics."""
