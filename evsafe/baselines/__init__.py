"""evsafe.baselines"""
