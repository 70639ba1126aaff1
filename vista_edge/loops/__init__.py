"""Loop closure retrieval: DBoW vocabularies (load, train), BoW scoring, token retrieval, the official detector."""

from vista_edge.loops.bow import BowVector, transform
from vista_edge.loops.detector import LoopCandidate, LoopDetector
from vista_edge.loops.retrieval import BowRetrieval, Retrieval, TokenRetrieval
from vista_edge.loops.train import train_vocabulary
from vista_edge.loops.vocabulary import Scoring, Vocabulary, Weighting, load_vocabulary, save_vocabulary

__all__ = [
    "BowRetrieval",
    "BowVector",
    "LoopCandidate",
    "LoopDetector",
    "Retrieval",
    "Scoring",
    "TokenRetrieval",
    "Vocabulary",
    "Weighting",
    "load_vocabulary",
    "save_vocabulary",
    "train_vocabulary",
    "transform",
]
