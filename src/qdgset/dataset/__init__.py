"""qdgset.dataset"""
