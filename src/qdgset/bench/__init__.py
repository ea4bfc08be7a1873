"""qdgset.bench"""
