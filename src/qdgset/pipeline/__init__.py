"""qdgset.pipeline"""
